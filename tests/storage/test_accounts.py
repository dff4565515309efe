"""Account lookups the API needs: the user-name map, a token by its hash, any user at all."""

from __future__ import annotations

from storage.accounts import has_users, token_by_hash, usernames
from storage.db import make_sessionmaker
from storage.models import Role
from storage.users import create_user, hash_token, issue_token, revoke_token


def test_the_name_map_holds_every_user_by_id(session, world):
    names = usernames(session)
    assert names == {
        world.admin.id: "ada",
        world.annotator.id: "ann",
        world.overseer.id: "otto",
    }
    late = create_user(session, username="Zoe", role=Role.ANNOTATOR, password=None)
    assert usernames(session)[late.id] == "Zoe"


def test_a_token_is_found_by_the_hash_of_its_secret_revoked_or_not(session, world):
    issued = issue_token(session, user_id=world.overseer.id, name="script")
    row = token_by_hash(session, hash_token(issued.token))
    assert row is not None and (row.id, row.user_id) == (issued.token_id, world.overseer.id)
    revoke_token(session, token_id=issued.token_id)
    again = token_by_hash(session, hash_token(issued.token))
    assert again is not None and again.revoked_at is not None
    assert token_by_hash(session, hash_token(issued.token + "x")) is None


def test_a_new_store_has_no_users_until_one_is_created(engine):
    with make_sessionmaker(engine)() as fresh:
        assert not has_users(fresh)
        create_user(fresh, username="first", role=Role.ADMIN, password=None)
        assert has_users(fresh)
