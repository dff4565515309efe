"""Users, passwords (argon2id through pwdlib) and API tokens (sha256 of a random secret).

Passwords are hashed with argon2id at pwdlib's recommended cost (argon2-cffi's defaults:
64 MiB, 3 passes, 4 lanes). Hashes written before migration 0004 are salted scrypt
(``scrypt$n$r$p$salt$hash``); they still verify and are replaced by an argon2id hash at
the user's next successful login. A login for an unknown, disabled or password-less user
verifies the password against a dummy argon2id hash of the same cost, so it takes as long
as a wrong password for a real user: the time of a refusal does not say who exists.

A username is 1 to 64 of ``A-Z a-z 0-9 _ . -`` and names one user whatever its case:
``Olga`` logs in as ``olga``, and no ``OLGA`` can be created beside her (the database
holds a unique index on ``lower(username)``, migration 0006). The name keeps the case it
was created with, for display. Names are compared by the database's ``lower()`` on both
sides, so a name imported from elsewhere outside that alphabet still matches itself.

An API token is ``spar_`` + 32 random bytes; only its sha256 is stored. Each token
expires (``DEFAULT_TOKEN_LIFETIME``, 30 days, unless issued with ``expires_in``), keeps
the time it was last used (written at most once per ``LAST_USED_RESOLUTION``), and is
refused from the moment it is revoked or its user is disabled: every lookup reads the
row, nothing is cached.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

from pwdlib import PasswordHash
from pwdlib.exceptions import PwdlibError
from pwdlib.hashers.argon2 import Argon2Hasher
from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.audit import record_audit
from storage.errors import AuthError, NotFoundError
from storage.models import ApiToken, Role, User
from storage.models.base import utcnow

MIN_PASSWORD_LENGTH = 8
MAX_PASSWORD_LENGTH = 1024  # hashing is linear in the length: refuse megabyte "passwords"
MAX_USERNAME_LENGTH = 64
USERNAME_PATTERN = r"^[A-Za-z0-9_.-]+$"  # ASCII: lower() means the same everywhere
MAX_TOKEN_NAME_LENGTH = 64
DEFAULT_TOKEN_LIFETIME = timedelta(days=30)
MAX_TOKEN_LIFETIME = timedelta(days=365)
LAST_USED_RESOLUTION = timedelta(minutes=1)  # a write per token per minute, not per request
TOKEN_PREFIX = "spar_"
_LOGIN_REFUSED = "wrong username or password"

# An argon2id hash of a random secret that nobody knows, at the cost of ARGON2 (a test
# checks that the two agree): verified in place of a real hash when there is none.
DUMMY_HASH = (
    "$argon2id$v=19$m=65536,t=3,p=4$WUUWHDK7ZnFSxYlH9fMUZw$"
    "TQpnMKPZrXTgBVcVvygQEnxsAxD74BcDilUBSmJHvmc"
)


class LegacyScryptHasher:
    """The scrypt hashes of before migration 0004, as a pwdlib hasher: they verify, and
    ``PasswordHash.verify_and_update`` replaces them with argon2id on success."""

    PREFIX = "scrypt"
    # n=2**14, r=8, p=1: the interactive-login setting the store used (~16 MiB).
    N, R, P = 2**14, 8, 1

    @classmethod
    def identify(cls, hash: str | bytes) -> bool:
        text = hash.decode() if isinstance(hash, bytes) else hash
        return text.startswith(cls.PREFIX + "$")

    def hash(self, password: str | bytes, *, salt: bytes | None = None) -> str:
        """``scrypt$n$r$p$salt_hex$hash_hex`` (kept so tests can make a legacy account)."""
        salt = salt if salt is not None else secrets.token_bytes(16)
        digest = hashlib.scrypt(
            _as_bytes(password), salt=salt, n=self.N, r=self.R, p=self.P, dklen=32
        )
        return f"{self.PREFIX}${self.N}${self.R}${self.P}${salt.hex()}${digest.hex()}"

    def verify(self, password: str | bytes, hash: str | bytes) -> bool:
        text = hash.decode() if isinstance(hash, bytes) else hash
        try:
            _, n, r, p, salt_hex, digest_hex = text.split("$")
            digest = hashlib.scrypt(
                _as_bytes(password),
                salt=bytes.fromhex(salt_hex),
                n=int(n),
                r=int(r),
                p=int(p),
                dklen=len(digest_hex) // 2,
            )
        except ValueError:
            return False
        return hmac.compare_digest(digest.hex(), digest_hex)

    def check_needs_rehash(self, hash: str | bytes) -> bool:
        return True  # always: argon2id replaces it


ARGON2 = Argon2Hasher()
PASSWORDS = PasswordHash((ARGON2, LegacyScryptHasher()))


def _as_bytes(value: str | bytes) -> bytes:
    return value.encode() if isinstance(value, str) else value


def hash_password(password: str) -> str:
    """An argon2id PHC string (``$argon2id$v=19$m=...``) of a password of acceptable length."""
    if not isinstance(password, str):
        raise AuthError("a password is a string")
    if not MIN_PASSWORD_LENGTH <= len(password) <= MAX_PASSWORD_LENGTH:
        raise AuthError(
            f"a password needs at least {MIN_PASSWORD_LENGTH} characters"
            f" (and at most {MAX_PASSWORD_LENGTH})"
        )
    return PASSWORDS.hash(password)


def verify_password(password: str, stored: str | None) -> tuple[bool, str | None]:
    """(matches, replacement hash or None); costs one argon2id check even with no hash."""
    if stored and any(hasher.identify(stored) for hasher in PASSWORDS.hashers):
        try:
            return PASSWORDS.verify_and_update(password, stored)
        except PwdlibError:
            pass  # a malformed stored hash matches nothing; pay the dummy's cost below
    PASSWORDS.verify(password, DUMMY_HASH)
    return False, None


def password_matches(password: str, stored: str | None) -> bool:
    """Whether a password matches a stored hash (None never matches)."""
    return verify_password(password, stored)[0]


def hash_token(token: str) -> str:
    """Tokens are long random secrets, so a plain sha256 is enough (no need to be slow)."""
    return hashlib.sha256(token.encode()).hexdigest()


def named(username: str) -> ColumnElement[bool]:
    """The condition "this user is called ``username``", whatever the case."""
    return func.lower(User.username) == func.lower(username)


def create_user(session: Session, *, username: str, role: Role | str, password: str | None) -> User:
    """Add a user; ``password=None`` makes an account that cannot log in. A name taken in
    any case (``Admin`` beside ``admin``) is refused."""
    if not username or len(username) > MAX_USERNAME_LENGTH:
        raise AuthError(f"a username is 1 to {MAX_USERNAME_LENGTH} characters")
    if not re.fullmatch(USERNAME_PATTERN, username):
        raise AuthError(f"a username is letters, digits and _ . - only, got {username!r}")
    holder = session.scalar(select(User.username).where(named(username)))
    if holder is not None:
        raise AuthError(_taken(username, holder))
    user = User(
        username=username,
        role=Role(role),
        password_hash=hash_password(password) if password is not None else None,
        disabled=False,
    )
    session.add(user)
    try:
        session.commit()
    except IntegrityError as exc:  # created by someone else meanwhile
        session.rollback()
        holder = session.scalar(select(User.username).where(named(username)))
        raise AuthError(_taken(username, holder or username)) from exc
    return user


def _taken(username: str, holder: str) -> str:
    if holder == username:
        return f"username {username!r} is taken"
    return f"username {username!r} is taken: usernames ignore case, and {holder!r} exists"


def authenticate(session: Session, *, username: str, password: str) -> User:
    """The user whose password this is, or ``AuthError`` (same message and cost either way).
    ``username`` matches whatever its case.

    A scrypt hash from before migration 0004 is replaced by an argon2id one here.
    """
    user = session.scalar(select(User).where(named(username)))
    stored = user.password_hash if user is not None and not user.disabled else None
    matches, replacement = verify_password(password, stored)
    if user is None or not matches:
        raise AuthError(_LOGIN_REFUSED)
    if replacement is not None:
        user.password_hash = replacement
        session.commit()
    return user


def set_password(session: Session, *, user_id: int, password: str) -> None:
    """Replace a user's password hash."""
    user = get_user(session, user_id)
    user.password_hash = hash_password(password)
    session.commit()


def get_user(session: Session, user_id: int) -> User:
    """The user, or ``NotFoundError``."""
    user = session.get(User, user_id)
    if user is None:
        raise NotFoundError(f"user {user_id} does not exist")
    return user


def list_users(session: Session) -> Sequence[User]:
    """Every user, in the order they were created."""
    return session.scalars(select(User).order_by(User.id)).all()


def set_role(
    session: Session, *, user_id: int, role: Role | str, actor_id: int | None = None
) -> User:
    """Change a user's role (audited)."""
    user = get_user(session, user_id)
    try:
        new_role = Role(role)
    except ValueError as exc:
        raise AuthError(f"unknown role {role!r}: one of {[r.value for r in Role]}") from exc
    previous, user.role = user.role, new_role
    # record_audit commits the session: the change and its audit row in one transaction.
    record_audit(
        session,
        action="user.role",
        actor_id=actor_id,
        target=f"user:{user_id}",
        detail={"from": str(previous), "to": str(new_role)},
    )
    return user


def disable_user(session: Session, *, user_id: int, actor_id: int | None = None) -> User:
    """Lock a user out: no login, and every live token revoked (audited)."""
    user = get_user(session, user_id)
    user.disabled = True
    now = utcnow()
    session.execute(
        update(ApiToken)
        .where(ApiToken.user_id == user_id, ApiToken.revoked_at.is_(None))
        .values(revoked_at=now)
    )
    record_audit(session, action="user.disable", actor_id=actor_id, target=f"user:{user_id}")
    return user


def enable_user(session: Session, *, user_id: int, actor_id: int | None = None) -> User:
    """Let a disabled user log in again (their old tokens stay revoked; audited)."""
    user = get_user(session, user_id)
    user.disabled = False
    record_audit(session, action="user.enable", actor_id=actor_id, target=f"user:{user_id}")
    return user


@dataclass(frozen=True)
class IssuedToken:
    """The plain token is shown once, here; only its hash is stored."""

    token_id: int
    token: str
    expires_at: datetime


def issue_token(
    session: Session,
    *,
    user_id: int,
    name: str,
    expires_in: timedelta | None = None,
) -> IssuedToken:
    """Create an API token for an enabled user, valid for ``expires_in`` (default 30 days)."""
    lifetime = DEFAULT_TOKEN_LIFETIME if expires_in is None else expires_in
    if not timedelta(0) < lifetime <= MAX_TOKEN_LIFETIME:
        raise AuthError(f"a token lives more than 0 s and at most {MAX_TOKEN_LIFETIME.days} days")
    if not name or len(name) > MAX_TOKEN_NAME_LENGTH:
        raise AuthError(f"a token name is 1 to {MAX_TOKEN_NAME_LENGTH} characters")
    user = get_user(session, user_id)
    if user.disabled:
        raise AuthError(f"user {user.username!r} is disabled: no token is issued")
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    now = utcnow()
    row = ApiToken(
        user_id=user_id,
        name=name,
        token_sha256=hash_token(token),
        created_at=now,
        expires_at=now + lifetime,
    )
    session.add(row)
    session.commit()
    return IssuedToken(token_id=row.id, token=token, expires_at=row.expires_at)


def live_token(session: Session, token: str) -> ApiToken:
    """The row of a live token (known, unrevoked, unexpired, of an enabled user), or
    ``AuthError``. Notes the use (at most once per ``LAST_USED_RESOLUTION``)."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == hash_token(token)))
    now = utcnow()
    if row is None:
        raise AuthError("invalid API token")
    if row.revoked_at is not None:
        raise AuthError("API token revoked")
    if row.expires_at <= now:
        raise AuthError(f"API token expired at {row.expires_at.isoformat()}")
    user = session.get(User, row.user_id)
    if user is None or user.disabled:
        raise AuthError("API token of a disabled user")
    if row.last_used_at is None or now - row.last_used_at >= LAST_USED_RESOLUTION:
        row.last_used_at = now
        session.commit()
    return row


def require_live_token(session: Session, token: str) -> Role:
    """The role of ``token``'s user, or ``AuthError`` unless the token is live: what
    ``live_token`` checks, in one statement when the token is fine and its use was noted
    recently (the server re-checks the token of every open WebSocket this way, twice a
    second). Anything else (unknown, revoked, expired, disabled, use to note) goes through
    ``live_token``, for its exact refusal and its write."""
    tokens, users = ApiToken.__table__, User.__table__
    row = session.execute(
        select(
            tokens.c.revoked_at,
            tokens.c.expires_at,
            tokens.c.last_used_at,
            users.c.disabled,
            users.c.role,
        )
        .join_from(tokens, users, users.c.id == tokens.c.user_id)
        .where(tokens.c.token_sha256 == hash_token(token))
    ).first()
    now = utcnow()
    if (
        row is not None
        and row.revoked_at is None
        and row.expires_at > now
        and not row.disabled
        and row.last_used_at is not None
        and now - row.last_used_at < LAST_USED_RESOLUTION
    ):
        return Role(row.role)
    return get_user(session, live_token(session, token).user_id).role


def token_expiry(session: Session, token: str) -> datetime:
    """When ``token`` expires (``AuthError`` for an unknown token)."""
    expires_at = session.scalar(
        select(ApiToken.expires_at).where(ApiToken.token_sha256 == hash_token(token))
    )
    if expires_at is None:
        raise AuthError("invalid API token")
    return expires_at


def user_for_token(session: Session, token: str) -> User:
    """The enabled user owning a live token, or ``AuthError`` (see ``live_token``)."""
    return get_user(session, live_token(session, token).user_id)


def list_tokens(session: Session, *, user_id: int | None = None) -> Sequence[ApiToken]:
    """Tokens (all, or one user's), newest first; revoked and expired ones included."""
    stmt = select(ApiToken).order_by(ApiToken.id.desc())
    if user_id is not None:
        stmt = stmt.where(ApiToken.user_id == user_id)
    return session.scalars(stmt).all()


def revoke_token(session: Session, *, token_id: int, actor_id: int | None = None) -> None:
    """Revoke a token, from now on (kept for the audit trail)."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"API token {token_id} does not exist")
    row.revoked_at = row.revoked_at or utcnow()
    record_audit(session, action="token.revoke", actor_id=actor_id, target=f"token:{token_id}")
