"""Usernames are unique whatever their case: a unique index on ``lower(username)``.

Before this revision ``Admin`` and ``ADMIN`` could be created beside ``admin``. A store
that holds such names cannot take the index as it is, so each later one is renamed
first: the account created first (the lowest id) keeps its name, and every other one
becomes ``<name>-<id>`` (``Admin-7``). Nothing else changes: sorties, steps, relabels,
tokens, audit rows and the password all refer to the user by id, so the renamed user
keeps everything and logs in with the new name. Each rename is written to the audit
trail (``user.rename``, with the old and new name) and to the migration's log.

Revision ID: 0006
Revises: 0005
"""

import logging
from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | Sequence[str] | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

log = logging.getLogger("alembic.runtime.migration")
INDEX = "uq_users_username_folded"
MAX_USERNAME_LENGTH = 64  # the column's length (0001)
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    """Rename the later holders of a name taken in another case, then add the index."""
    conn = op.get_bind()
    users = sa.table("users", sa.column("id", BigId), sa.column("username", sa.String(64)))
    audit = sa.table(
        "audit_events",
        sa.column("action", sa.String(64)),
        sa.column("target", sa.String(128)),
        sa.column("detail", sa.JSON()),
        sa.column("created_at", sa.DateTime(timezone=True)),
    )
    # The database's lower(), not Python's: the index will fold names with that one.
    rows = conn.execute(
        sa.select(users.c.id, users.c.username, sa.func.lower(users.c.username)).order_by(
            users.c.id
        )
    ).all()
    taken = {folded for _id, _name, folded in rows}
    kept: dict[str, str] = {}  # folded name -> the name the oldest account keeps
    for user_id, name, folded in rows:
        if folded not in kept:
            kept[folded] = name
            continue
        new_name = _free_name(conn, name, user_id, taken)
        taken.add(_fold(conn, new_name))
        conn.execute(users.update().where(users.c.id == user_id).values(username=new_name))
        conn.execute(
            audit.insert().values(
                action="user.rename",
                target=f"user:{user_id}",
                detail={
                    "from": name,
                    "to": new_name,
                    "why": "usernames ignore case (migration 0006): an older account has it",
                },
                created_at=datetime.now(UTC),
            )
        )
        log.warning(
            "user %d renamed from %r to %r: usernames now ignore case and an older account"
            " is called %r",
            user_id,
            name,
            new_name,
            kept[folded],
        )
    op.create_index(INDEX, "users", [sa.text("lower(username)")], unique=True)


def _free_name(conn: sa.Connection, name: str, user_id: int, taken: set[str]) -> str:
    """``<name>-<id>`` (the name cut to fit), with a counter after it if even that is taken."""
    attempt = 0
    while True:
        suffix = f"-{user_id}" if attempt == 0 else f"-{user_id}-{attempt}"
        candidate = name[: MAX_USERNAME_LENGTH - len(suffix)] + suffix
        if _fold(conn, candidate) not in taken:
            return candidate
        attempt += 1


def _fold(conn: sa.Connection, name: str) -> str:
    return str(conn.execute(sa.select(sa.func.lower(sa.literal(name)))).scalar_one())


def downgrade() -> None:
    """Drop the index (the renamed users keep their new names)."""
    op.drop_index(INDEX, table_name="users")
