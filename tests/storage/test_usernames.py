"""A username names one user whatever its case: ``Olga`` beside ``olga`` is refused, by
the code and by the database, and every lookup by name finds her in any case. A store
migrated from before 0006 with such twins keeps every row; the later twins are renamed."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from sqlalchemy import select, text
from sqlalchemy.exc import IntegrityError

from storage.accounts import user_by_name
from storage.db import make_engine, make_sessionmaker
from storage.errors import AuthError
from storage.migrate import head_revision, upgrade
from storage.models import AuditEvent, Role, User
from storage.portable import NameMaps
from storage.users import authenticate, create_user
from tests.exact import raises_exactly


def test_a_name_taken_in_another_case_is_refused_with_the_holder(session):
    create_user(session, username="olga", role=Role.OVERSEER, password=None)
    for twin in ("Olga", "OLGA", "oLgA"):
        with raises_exactly(
            AuthError, f"username {twin!r} is taken: usernames ignore case, and 'olga' exists"
        ):
            create_user(session, username=twin, role=Role.ADMIN, password=None)
    with raises_exactly(AuthError, "username 'olga' is taken"):
        create_user(session, username="olga", role=Role.ADMIN, password=None)
    assert [u.username for u in session.scalars(select(User))] == ["olga"]


def test_the_database_refuses_twins_the_code_did_not_see(session):
    create_user(session, username="Bob", role=Role.OVERSEER, password=None)
    with pytest.raises(IntegrityError):
        session.execute(
            text(
                "INSERT INTO users (username, role, disabled, created_at)"
                " VALUES ('BOB', 'admin', false, :t)"
            ),
            {"t": datetime.now(UTC)},
        )
        session.flush()
    session.rollback()


def test_lookups_by_name_ignore_case_and_names_keep_theirs(session):
    created = create_user(session, username="Olga", role=Role.OVERSEER, password="olga-pass-1")
    for spelled in ("olga", "OLGA", "Olga"):
        assert user_by_name(session, spelled).id == created.id
        assert authenticate(session, username=spelled, password="olga-pass-1").id == created.id
        assert NameMaps(session).user_id(spelled) == created.id  # an import's authors
    assert user_by_name(session, "olga").username == "Olga"  # shown as it was created


def test_a_name_outside_the_alphabet_is_refused(session):
    for bad in ("olga smith", "olga\u0301", "ölga", "olga/..", "o\x00"):
        with pytest.raises(AuthError, match=r"letters, digits and _ \. - only"):
            create_user(session, username=bad, role=Role.OVERSEER, password=None)


def _insert_user(conn, user_id: int, name: str, role: str = "overseer") -> None:
    conn.execute(
        text(
            "INSERT INTO users (id, username, role, disabled, created_at)"
            " VALUES (:i, :n, :r, false, :t)"
        ),
        {"i": user_id, "n": name, "r": role, "t": datetime(2026, 11, 1, tzinfo=UTC)},
    )


def test_0006_renames_the_later_twins_and_keeps_everything_they_own(empty_db_url):
    engine = make_engine(empty_db_url)
    try:
        upgrade(engine, "0005")
        with engine.begin() as conn:
            _insert_user(conn, 1, "admin", "admin")
            _insert_user(conn, 2, "Admin", "admin")
            _insert_user(conn, 3, "ADMIN")
            _insert_user(conn, 4, "admin-2")  # the rename's first choice is taken
            _insert_user(conn, 5, "olga")
            conn.execute(
                text(
                    "INSERT INTO api_tokens (id, user_id, name, token_sha256, created_at,"
                    " expires_at) VALUES (1, 2, 'script', :sha, :t, :e)"
                ),
                {
                    "sha": "a" * 64,
                    "t": datetime(2026, 11, 1, tzinfo=UTC),
                    "e": datetime(2099, 1, 1, tzinfo=UTC),
                },
            )
            conn.execute(
                text(
                    "INSERT INTO audit_events (actor_id, action, detail, created_at)"
                    " VALUES (3, 'sortie.stop', '{}', :t)"
                ),
                {"t": datetime(2026, 11, 2, tzinfo=UTC)},
            )
        assert upgrade(engine) == head_revision()
        with make_sessionmaker(engine)() as session:
            names = {u.id: u.username for u in session.scalars(select(User))}
            assert names == {1: "admin", 2: "Admin-2-1", 3: "ADMIN-3", 4: "admin-2", 5: "olga"}
            renamed = select(AuditEvent).where(AuditEvent.action == "user.rename")
            renames = {e.target: e.detail for e in session.scalars(renamed)}
            assert renames.keys() == {"user:2", "user:3"}
            assert renames["user:2"]["from"] == "Admin" and renames["user:2"]["to"] == "Admin-2-1"
            # What the renamed users own is still theirs: rows point at ids, not names.
            assert session.execute(text("SELECT user_id FROM api_tokens")).scalar_one() == 2
            assert (
                session.scalar(
                    select(AuditEvent.actor_id).where(AuditEvent.action == "sortie.stop")
                )
                == 3
            )
            assert {u.role for u in session.scalars(select(User)) if u.id in (1, 2)} == {Role.ADMIN}
            # And from now on the database keeps the rule.
            with pytest.raises(AuthError, match="usernames ignore case"):
                create_user(session, username="OLGA", role=Role.ADMIN, password=None)
    finally:
        engine.dispose()
