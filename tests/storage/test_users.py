"""Accounts, passwords and API tokens: what a login or a request with a token may do."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta
from typing import TypeVar

import pytest
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from storage.db import make_engine, make_sessionmaker
from storage.errors import AuthError, NotFoundError
from storage.models import ApiToken, AuditEvent, Role, User
from storage.models.base import utcnow
from storage.users import (
    ARGON2,
    DEFAULT_TOKEN_LIFETIME,
    DUMMY_HASH,
    LAST_USED_RESOLUTION,
    LegacyScryptHasher,
    authenticate,
    create_user,
    disable_user,
    enable_user,
    get_user,
    hash_password,
    issue_token,
    list_tokens,
    list_users,
    live_token,
    password_matches,
    revoke_token,
    set_password,
    set_role,
    user_for_token,
    verify_password,
)
from tests.exact import raises_exactly

T = TypeVar("T")


def _row(session: Session, model: type[T], key: int) -> T:
    """The row with this key (the test fails if there is none)."""
    row = session.get(model, key)
    assert row is not None, f"no {model.__name__} {key}"
    return row


@contextmanager
def _elsewhere(db_url: str) -> Iterator[Session]:
    """A session on its own engine: it sees only what was committed."""
    engine = make_engine(db_url)
    try:
        with make_sessionmaker(engine)() as other:
            yield other
    finally:
        engine.dispose()


def _stored_hash(db_url: str, username: str) -> str | None:
    with _elsewhere(db_url) as other:
        return other.scalar(select(User.password_hash).where(User.username == username))


def test_passwords_are_stored_as_salted_argon2id_and_verified(session):
    a = create_user(session, username="alice", role=Role.ADMIN, password="correct horse")
    b = create_user(session, username="bob", role="annotator", password="correct horse")
    assert a.password_hash and a.password_hash.startswith("$argon2id$")
    assert "correct horse" not in a.password_hash
    assert a.password_hash != b.password_hash  # salted
    assert authenticate(session, username="alice", password="correct horse").id == a.id
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="alice", password="wrong horse!")
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="nobody", password="correct horse")
    set_password(session, user_id=a.id, password="battery staple")
    assert authenticate(session, username="alice", password="battery staple").id == a.id
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="alice", password="correct horse")
    for bad in ("short", "x" * 1025):
        with pytest.raises(AuthError, match="at least 8 characters"):
            create_user(session, username="carl", role=Role.OVERSEER, password=bad)
    with pytest.raises(AuthError, match="taken"):
        create_user(session, username="alice", role=Role.OVERSEER, password=None)
    with pytest.raises(AuthError, match="1 to 64"):
        create_user(session, username="", role=Role.OVERSEER, password=None)
    assert [u.username for u in list_users(session)] == ["alice", "bob"]


def test_an_account_without_a_password_cannot_log_in(session):
    ghost = create_user(session, username="ghost", role=Role.ANNOTATOR, password=None)
    assert ghost.password_hash is None
    for attempt in ("", "anything at all", "None"):
        with pytest.raises(AuthError, match="wrong username or password"):
            authenticate(session, username="ghost", password=attempt)
    # A stored value that is no hash we know matches nothing either.
    session.execute(update(User).where(User.id == ghost.id).values(password_hash="plain text"))
    session.commit()
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="ghost", password="plain text")


def test_a_scrypt_hash_is_upgraded_to_argon2id_at_the_next_successful_login(session, db_url):
    legacy = LegacyScryptHasher().hash("old but good")
    user = create_user(session, username="vera", role=Role.ADMIN, password=None)
    session.execute(update(User).where(User.id == user.id).values(password_hash=legacy))
    session.commit()
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="vera", password="old but bad!")
    assert _stored_hash(db_url, "vera") == legacy  # a failed login changes nothing
    assert authenticate(session, username="vera", password="old but good").id == user.id
    upgraded = _stored_hash(db_url, "vera")
    assert upgraded is not None and upgraded.startswith("$argon2id$")
    assert not ARGON2.check_needs_rehash(upgraded)
    assert authenticate(session, username="vera", password="old but good").id == user.id
    assert _stored_hash(db_url, "vera") == upgraded  # an up-to-date hash is kept


def test_every_refusal_costs_one_argon2id_verification(session, monkeypatch):
    # No username oracle: unknown, disabled and password-less users are refused after the
    # same work as a wrong password for a real user (one argon2id verification at the
    # store's cost), not sooner. Counted, not timed: bench/auth.py measures the times.
    create_user(session, username="rita", role=Role.OVERSEER, password="real secret")
    locked = create_user(session, username="lock", role=Role.OVERSEER, password="real secret")
    disable_user(session, user_id=locked.id)
    create_user(session, username="nopw", role=Role.OVERSEER, password=None)
    assert not ARGON2.check_needs_rehash(DUMMY_HASH)  # the dummy costs what a real hash does
    verified: list[str] = []
    real_verify = ARGON2.verify

    def counting_verify(password, hash):
        verified.append(hash)
        return real_verify(password, hash)

    monkeypatch.setattr(ARGON2, "verify", counting_verify)
    for username, password in [
        ("rita", "wrong secret"),
        ("nobody", "real secret"),
        ("lock", "real secret"),  # the right password of a disabled user
        ("nopw", "real secret"),
    ]:
        verified.clear()
        with pytest.raises(AuthError, match=r"^wrong username or password$"):
            authenticate(session, username=username, password=password)
        assert len(verified) == 1, username
        assert (verified[0] == DUMMY_HASH) is (username != "rita"), username


def test_tokens_are_stored_as_hashes_and_revocation_is_immediate(session, world, db_url):
    issued = issue_token(session, user_id=world.admin.id, name="ci")
    stored = session.scalars(select(ApiToken.token_sha256)).all()
    assert issued.token not in stored and len(stored[0]) == 64
    # 32 random bytes, URL-safe base64 (43 characters) after the prefix
    assert issued.token.startswith("spar_") and len(issued.token) == len("spar_") + 43
    assert user_for_token(session, issued.token).id == world.admin.id
    assert live_token(session, issued.token).id == issued.token_id  # e.g. to log out
    other = make_engine(db_url)  # another process, e.g. the admin's request: its own pool
    try:
        with make_sessionmaker(other)() as admin_session:
            revoke_token(admin_session, token_id=issued.token_id, actor_id=world.admin.id)
    finally:
        other.dispose()
    with pytest.raises(AuthError, match="revoked"):
        user_for_token(session, issued.token)
    with pytest.raises(AuthError, match="invalid API token"):
        user_for_token(session, "spar_not-a-token")
    with pytest.raises(NotFoundError):
        revoke_token(session, token_id=9999)
    actions = session.scalars(select(AuditEvent.action)).all()
    assert "token.revoke" in actions


def test_tokens_expire(session, world, monkeypatch):
    before = utcnow()
    default = issue_token(session, user_id=world.overseer.id, name="console")
    lifetime = DEFAULT_TOKEN_LIFETIME
    assert before + lifetime <= default.expires_at <= utcnow() + lifetime
    hour = timedelta(hours=1)
    short = issue_token(session, user_id=world.overseer.id, name="pad", expires_in=hour)
    session.expire_all()
    assert _row(session, ApiToken, short.token_id).expires_at == short.expires_at
    stored = _row(session, ApiToken, short.token_id)
    assert stored.expires_at - stored.created_at == hour  # counted from its creation
    start = utcnow()
    monkeypatch.setattr("storage.users.utcnow", lambda: start + timedelta(minutes=59))
    assert user_for_token(session, short.token).id == world.overseer.id
    monkeypatch.setattr("storage.users.utcnow", lambda: start + timedelta(hours=1, seconds=1))
    with pytest.raises(AuthError, match="expired"):
        user_for_token(session, short.token)
    assert user_for_token(session, default.token).id == world.overseer.id
    monkeypatch.setattr("storage.users.utcnow", lambda: start + DEFAULT_TOKEN_LIFETIME)
    with pytest.raises(AuthError, match="expired"):
        user_for_token(session, default.token)
    for bad in (timedelta(0), timedelta(seconds=-5), timedelta(days=366)):
        with pytest.raises(AuthError, match="at most 365 days"):
            issue_token(session, user_id=world.overseer.id, name="x", expires_in=bad)
    with pytest.raises(AuthError, match="token name"):
        issue_token(session, user_id=world.overseer.id, name="")
    with pytest.raises(NotFoundError):
        issue_token(session, user_id=4242, name="x")


def test_last_use_is_noted_at_most_once_a_minute(session, world, monkeypatch, db_url):
    issued = issue_token(session, user_id=world.annotator.id, name="laptop")

    def last_used():
        with _elsewhere(db_url) as other:
            return _row(other, ApiToken, issued.token_id).last_used_at

    assert last_used() is None
    t0 = utcnow()
    for seconds, noted in [(0, 0), (30, 0), (LAST_USED_RESOLUTION.seconds, 60), (70, 60)]:
        monkeypatch.setattr("storage.users.utcnow", lambda s=seconds: t0 + timedelta(seconds=s))
        user_for_token(session, issued.token)
        assert last_used() == t0 + timedelta(seconds=noted), seconds


def test_a_disabled_users_tokens_are_refused(session, world):
    kept = issue_token(session, user_id=world.annotator.id, name="laptop")
    # Disabled by hand (not through disable_user): the token is not revoked, still refused.
    session.execute(update(User).where(User.id == world.annotator.id).values(disabled=True))
    session.commit()
    with pytest.raises(AuthError, match="disabled"):
        user_for_token(session, kept.token)
    with pytest.raises(AuthError, match="disabled"):
        issue_token(session, user_id=world.annotator.id, name="another")
    session.execute(update(User).where(User.id == world.annotator.id).values(disabled=False))
    session.commit()
    assert user_for_token(session, kept.token).id == world.annotator.id

    # disable_user also revokes every live token, so enabling again does not revive them.
    a = issue_token(session, user_id=world.overseer.id, name="a")
    b = issue_token(session, user_id=world.overseer.id, name="b")
    disable_user(session, user_id=world.overseer.id, actor_id=world.admin.id)
    for issued in (a, b):
        with pytest.raises(AuthError):
            user_for_token(session, issued.token)
    tokens = list_tokens(session, user_id=world.overseer.id)
    assert [t.id for t in tokens] == [b.token_id, a.token_id]
    assert all(t.revoked_at is not None for t in tokens)
    enable_user(session, user_id=world.overseer.id, actor_id=world.admin.id)
    with pytest.raises(AuthError, match="revoked"):
        user_for_token(session, a.token)
    fresh = issue_token(session, user_id=world.overseer.id, name="c")
    assert user_for_token(session, fresh.token).id == world.overseer.id
    assert len(list_tokens(session)) == 4
    actions = session.scalars(select(AuditEvent.action).order_by(AuditEvent.id)).all()
    assert actions == ["user.disable", "user.enable"]


def test_roles_can_be_changed_and_unknown_roles_are_refused(session, world):
    assert set_role(session, user_id=world.overseer.id, role="annotator").role is Role.ANNOTATOR
    session.expire_all()
    assert _row(session, User, world.overseer.id).role is Role.ANNOTATOR
    with pytest.raises(AuthError, match="unknown role 'pilot'"):
        set_role(session, user_id=world.overseer.id, role="pilot")
    with pytest.raises(NotFoundError):
        set_role(session, user_id=4242, role=Role.ADMIN)


def test_refusals_say_exactly_why(session, world, monkeypatch):
    admin, annotator = world.admin.id, world.annotator.id
    roles = "['overseer', 'annotator', 'admin']"
    cases = [
        (lambda: hash_password(12345678), "a password is a string"),  # type: ignore[arg-type]
        (
            lambda: hash_password("seven77"),
            "a password needs at least 8 characters (and at most 1024)",
        ),
        (
            lambda: create_user(session, username="x" * 65, role="admin", password=None),
            "a username is 1 to 64 characters",
        ),
        (
            lambda: create_user(session, username="ada", role="admin", password=None),
            "username 'ada' is taken",
        ),
        (
            lambda: set_role(session, user_id=annotator, role="pilot"),
            f"unknown role 'pilot': one of {roles}",
        ),
        (
            lambda: issue_token(session, user_id=admin, name="x", expires_in=timedelta(0)),
            "a token lives more than 0 s and at most 365 days",
        ),
        (
            lambda: issue_token(session, user_id=admin, name="n" * 65),
            "a token name is 1 to 64 characters",
        ),
        (lambda: user_for_token(session, "spar_nope"), "invalid API token"),
    ]
    for call, message in cases:
        with raises_exactly(AuthError, message):
            call()
    for call, message in [
        (lambda: get_user(session, 4242), "user 4242 does not exist"),
        (lambda: revoke_token(session, token_id=4242), "API token 4242 does not exist"),
    ]:
        with raises_exactly(NotFoundError, message):
            call()
    revoked = issue_token(session, user_id=world.admin.id, name="r")
    revoke_token(session, token_id=revoked.token_id)
    with raises_exactly(AuthError, "API token revoked"):
        user_for_token(session, revoked.token)
    expiring = issue_token(
        session, user_id=world.admin.id, name="e", expires_in=timedelta(days=365)
    )
    monkeypatch.setattr("storage.users.utcnow", lambda: expiring.expires_at)
    with raises_exactly(AuthError, f"API token expired at {expiring.expires_at.isoformat()}"):
        user_for_token(session, expiring.token)
    monkeypatch.setattr(
        "storage.users.utcnow", lambda: expiring.expires_at - timedelta(microseconds=1)
    )
    assert user_for_token(session, expiring.token).id == world.admin.id
    monkeypatch.undo()
    held = issue_token(session, user_id=world.annotator.id, name="h")
    session.execute(update(User).where(User.id == world.annotator.id).values(disabled=True))
    session.commit()
    with raises_exactly(AuthError, "API token of a disabled user"):
        user_for_token(session, held.token)
    with raises_exactly(AuthError, "user 'ann' is disabled: no token is issued"):
        issue_token(session, user_id=world.annotator.id, name="h2")


def test_the_limits_themselves_are_allowed(session, world):
    assert create_user(session, username="u" * 64, role="admin", password=None).id
    hash_password("8 chars!")
    hash_password("x" * 1024)
    assert issue_token(
        session, user_id=world.admin.id, name="n" * 64, expires_in=timedelta(days=365)
    )


def test_the_scrypt_hasher_reads_the_hashes_the_store_used_to_write():
    legacy = LegacyScryptHasher()
    salt = bytes(range(16))
    stored = legacy.hash("old but good", salt=salt)
    assert stored.startswith("scrypt$16384$8$1$000102030405060708090a0b0c0d0e0f$")
    assert len(stored.rsplit("$", 1)[1]) == 64  # 32-byte digest
    assert stored == legacy.hash(b"old but good", salt=salt)  # deterministic for a salt
    fresh = legacy.hash("old but good")
    assert fresh != stored and len(fresh.split("$")[4]) == 32  # a fresh 16-byte salt
    assert LegacyScryptHasher.identify(stored) and LegacyScryptHasher.identify(stored.encode())
    assert not LegacyScryptHasher.identify("scrypt") and not LegacyScryptHasher.identify(DUMMY_HASH)
    assert legacy.verify("old but good", stored) and legacy.verify(b"old but good", stored.encode())
    assert not legacy.verify("old but bad!", stored)
    for broken in ("scrypt$1$2", "scrypt$x$8$1$00$00", stored.replace("$8$", "$0$")):
        assert not legacy.verify("old but good", broken)
    assert legacy.check_needs_rehash(stored)
    assert verify_password("old but good", stored)[0] is True
    replacement = verify_password("old but good", stored)[1]
    assert replacement is not None and replacement.startswith("$argon2id$v=19$m=65536,t=3,p=4$")
    assert verify_password("old but good", replacement) == (True, None)
    assert verify_password("old but bad!", replacement) == (False, None)
    assert password_matches("old but good", stored) is True
    assert password_matches("x" * 8, None) is False
    assert ARGON2.identify(replacement) and not ARGON2.identify(stored)


def test_disabling_revokes_only_live_tokens_and_role_changes_are_audited(session, world, db_url):
    old = issue_token(session, user_id=world.overseer.id, name="old")
    revoke_token(session, token_id=old.token_id, actor_id=world.overseer.id)
    with _elsewhere(db_url) as other:
        first_revocation = _row(other, ApiToken, old.token_id).revoked_at
    live = issue_token(session, user_id=world.overseer.id, name="live")
    other_user = issue_token(session, user_id=world.admin.id, name="admin's")
    disable_user(session, user_id=world.overseer.id, actor_id=world.admin.id)
    set_role(session, user_id=world.annotator.id, role=Role.ADMIN, actor_id=world.admin.id)
    with _elsewhere(db_url) as other:
        assert _row(other, User, world.overseer.id).disabled is True
        assert _row(other, User, world.annotator.id).role is Role.ADMIN
        assert _row(other, ApiToken, old.token_id).revoked_at == first_revocation
        assert _row(other, ApiToken, live.token_id).revoked_at is not None
        assert _row(other, ApiToken, other_user.token_id).revoked_at is None
        events = other.scalars(select(AuditEvent).order_by(AuditEvent.id)).all()
        assert [(e.action, e.actor_id, e.target) for e in events] == [
            ("token.revoke", world.overseer.id, f"token:{old.token_id}"),
            ("user.disable", world.admin.id, f"user:{world.overseer.id}"),
            ("user.role", world.admin.id, f"user:{world.annotator.id}"),
        ]
        assert events[-1].detail == {"from": "annotator", "to": "admin"}
    enable_user(session, user_id=world.overseer.id, actor_id=world.annotator.id)
    with _elsewhere(db_url) as other:
        assert _row(other, User, world.overseer.id).disabled is False
        last = other.scalars(select(AuditEvent).order_by(AuditEvent.id.desc())).first()
        assert last is not None
        assert (last.action, last.actor_id, last.target) == (
            "user.enable",
            world.annotator.id,
            f"user:{world.overseer.id}",
        )
    with _elsewhere(db_url) as other:
        assert other.scalar(select(ApiToken.name).where(ApiToken.id == live.token_id)) == "live"
