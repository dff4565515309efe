from __future__ import annotations

import pytest
from sqlalchemy import select

from storage.errors import AuthError
from storage.models import ApiToken, Role, User
from storage.users import (
    authenticate,
    create_user,
    issue_token,
    revoke_token,
    set_password,
    user_for_token,
)


def test_passwords_are_stored_salted_and_verified(session):
    a = create_user(session, username="alice", role=Role.ADMIN, password="correct horse")
    b = create_user(session, username="bob", role="annotator", password="correct horse")
    assert a.password_hash and "correct horse" not in a.password_hash
    assert a.password_hash != b.password_hash  # salted
    assert authenticate(session, username="alice", password="correct horse").id == a.id
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="alice", password="wrong horse!")
    with pytest.raises(AuthError, match="wrong username or password"):
        authenticate(session, username="nobody", password="correct horse")
    set_password(session, user_id=a.id, password="battery staple")
    assert authenticate(session, username="alice", password="battery staple").id == a.id
    with pytest.raises(AuthError, match="at least"):
        create_user(session, username="carl", role=Role.OVERSEER, password="short")
    with pytest.raises(AuthError, match="taken"):
        create_user(session, username="alice", role=Role.OVERSEER, password=None)
    nopass = session.scalar(select(User).where(User.username == "bob"))
    assert nopass.role is Role.ANNOTATOR


def test_tokens_are_stored_as_hashes_and_can_be_revoked(session, world):
    issued = issue_token(session, user_id=world.admin.id, name="ci")
    stored = session.scalars(select(ApiToken.token_sha256)).all()
    assert issued.token not in stored and len(stored[0]) == 64
    assert user_for_token(session, issued.token).id == world.admin.id
    revoke_token(session, token_id=issued.token_id)
    with pytest.raises(AuthError, match="revoked"):
        user_for_token(session, issued.token)
    with pytest.raises(AuthError):
        user_for_token(session, "spar_not-a-token")
