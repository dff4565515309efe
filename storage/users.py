"""Users, passwords (salted scrypt) and API tokens (sha256 of a random secret)."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.errors import AuthError, NotFoundError
from storage.models import ApiToken, Role, User
from storage.models.base import utcnow

# scrypt cost: n=2**14, r=8, p=1 is the interactive-login setting (~16 MiB, tens of ms).
_SCRYPT_N, _SCRYPT_R, _SCRYPT_P = 2**14, 8, 1
_SCRYPT_PREFIX = "scrypt"
MIN_PASSWORD_LENGTH = 8


def hash_password(password: str) -> str:
    """``scrypt$n$r$p$salt_hex$hash_hex``: self-describing so the cost can be raised later."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise AuthError(f"a password needs at least {MIN_PASSWORD_LENGTH} characters")
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(
        password.encode(), salt=salt, n=_SCRYPT_N, r=_SCRYPT_R, p=_SCRYPT_P, dklen=32
    )
    return f"{_SCRYPT_PREFIX}${_SCRYPT_N}${_SCRYPT_R}${_SCRYPT_P}${salt.hex()}${digest.hex()}"


def password_matches(password: str, stored: str | None) -> bool:
    """Constant-time check of a password against a stored hash (None never matches)."""
    if not stored:
        return False
    try:
        prefix, n, r, p, salt_hex, digest_hex = stored.split("$")
        if prefix != _SCRYPT_PREFIX:
            return False
        digest = hashlib.scrypt(
            password.encode(),
            salt=bytes.fromhex(salt_hex),
            n=int(n),
            r=int(r),
            p=int(p),
            dklen=len(digest_hex) // 2,
        )
    except ValueError:
        return False
    return hmac.compare_digest(digest.hex(), digest_hex)


def hash_token(token: str) -> str:
    """Tokens are long random secrets, so a plain sha256 is enough (no need to be slow)."""
    return hashlib.sha256(token.encode()).hexdigest()


def create_user(session: Session, *, username: str, role: Role | str, password: str | None) -> User:
    """Add a user; ``password=None`` makes an account that cannot log in."""
    if not username or len(username) > 64:
        raise AuthError("a username is 1 to 64 characters")
    user = User(
        username=username,
        role=Role(role),
        password_hash=hash_password(password) if password is not None else None,
        disabled=False,
    )
    session.add(user)
    try:
        session.commit()
    except IntegrityError as exc:
        session.rollback()
        raise AuthError(f"username {username!r} is taken") from exc
    return user


def authenticate(session: Session, *, username: str, password: str) -> User:
    """The user whose password this is, or ``AuthError`` (same message either way)."""
    user = session.scalar(select(User).where(User.username == username))
    if user is None or user.disabled or not password_matches(password, user.password_hash):
        raise AuthError("wrong username or password")
    return user


def set_password(session: Session, *, user_id: int, password: str) -> None:
    """Replace a user's password hash."""
    user = _user(session, user_id)
    user.password_hash = hash_password(password)
    session.commit()


@dataclass(frozen=True)
class IssuedToken:
    """The plain token is shown once, here; only its hash is stored."""

    token_id: int
    token: str


def issue_token(session: Session, *, user_id: int, name: str) -> IssuedToken:
    """Create an API token for a user."""
    _user(session, user_id)
    token = "spar_" + secrets.token_urlsafe(32)
    row = ApiToken(user_id=user_id, name=name, token_sha256=hash_token(token))
    session.add(row)
    session.commit()
    return IssuedToken(token_id=row.id, token=token)


def user_for_token(session: Session, token: str) -> User:
    """The enabled user owning a live token, or ``AuthError``."""
    row = session.scalar(
        select(ApiToken).where(
            ApiToken.token_sha256 == hash_token(token), ApiToken.revoked_at.is_(None)
        )
    )
    user = session.get(User, row.user_id) if row is not None else None
    if user is None or user.disabled:
        raise AuthError("invalid or revoked API token")
    return user


def revoke_token(session: Session, *, token_id: int) -> None:
    """Revoke a token (kept for the audit trail)."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"API token {token_id} does not exist")
    row.revoked_at = row.revoked_at or utcnow()
    session.commit()


def _user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFoundError(f"user {user_id} does not exist")
    return user
