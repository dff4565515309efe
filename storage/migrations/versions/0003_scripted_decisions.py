"""A fourth decision source: 'scripted', the scripted overseer deciding (auto mode).

Until now 'auto' was the only non-human source; the console's auto mode has the scripted
overseer decide, and the store must say so, so that a dataset can keep people's
decisions apart from the script's. The CHECK on ``steps.decision_source`` is widened.

SQLite cannot alter a CHECK in place. Widening a CHECK changes no stored byte, which is
the case SQLite documents for editing the schema text directly ("Making other kinds of
table schema changes", the writable_schema procedure): rebuilding ``steps`` instead
would have to drop a table that relabels reference with ON DELETE RESTRICT. The edit is
checked: the old text must be found exactly once and the database must pass
``PRAGMA integrity_check`` afterwards.

Revision ID: 0003
Revises: 0002
"""

from collections.abc import Sequence

from alembic import op
from sqlalchemy import text

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

CONSTRAINT = "ck_steps_decision_source"
OLD_VALUES = ("human", "timeout", "auto")
NEW_VALUES = ("human", "timeout", "auto", "scripted")


def _check(values: Sequence[str]) -> str:
    listed = ", ".join(f"'{v}'" for v in values)
    return f"decision_source IN ({listed})"


def _sqlite_rewrite_check(old: str, new: str) -> None:
    conn = op.get_bind()
    ddl = conn.execute(
        text("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'steps'")
    ).scalar_one()
    if ddl.count(old) != 1:
        raise RuntimeError(f"steps DDL does not hold {old!r} exactly once; refusing to edit it")
    version = int(conn.execute(text("PRAGMA schema_version")).scalar_one())
    conn.execute(text("PRAGMA writable_schema = ON"))
    conn.execute(
        text("UPDATE sqlite_master SET sql = :sql WHERE type = 'table' AND name = 'steps'"),
        {"sql": ddl.replace(old, new)},
    )
    # Bumping the schema version makes every connection re-read the edited schema.
    conn.execute(text(f"PRAGMA schema_version = {version + 1}"))
    conn.execute(text("PRAGMA writable_schema = OFF"))
    result = conn.execute(text("PRAGMA integrity_check")).scalar_one()
    if result != "ok":
        raise RuntimeError(f"integrity check failed after widening {CONSTRAINT}: {result}")


def _postgres_replace_check(values: Sequence[str]) -> None:
    # Raw SQL: op.drop_constraint would prefix the name again through the naming convention.
    op.execute(f"ALTER TABLE steps DROP CONSTRAINT {CONSTRAINT}")
    op.execute(f"ALTER TABLE steps ADD CONSTRAINT {CONSTRAINT} CHECK ({_check(values)})")


def upgrade() -> None:
    """Admit 'scripted' in steps.decision_source."""
    if op.get_context().dialect.name == "sqlite":
        _sqlite_rewrite_check(_check(OLD_VALUES), _check(NEW_VALUES))
    else:
        _postgres_replace_check(NEW_VALUES)


def downgrade() -> None:
    """Narrow the CHECK again; refused while a step says 'scripted' (nothing is rewritten)."""
    scripted = op.get_bind().execute(
        text("SELECT count(*) FROM steps WHERE decision_source = 'scripted'")
    )
    if int(scripted.scalar_one()):
        raise RuntimeError(
            "cannot downgrade below 0003: steps decided by the scripted overseer are stored"
        )
    if op.get_context().dialect.name == "sqlite":
        _sqlite_rewrite_check(_check(NEW_VALUES), _check(OLD_VALUES))
    else:
        _postgres_replace_check(OLD_VALUES)
