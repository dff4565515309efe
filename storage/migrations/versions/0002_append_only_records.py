"""Append-only records: the database itself refuses UPDATE on steps and relabels.

A step is what happened and a relabel is what an annotator said; a correction is a new
relabel revision, never an edit. Deleting (a whole sortie, through storage.sorties) stays
possible.

Revision ID: 0002
Revises: 0001
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("steps", "relabels")


def upgrade() -> None:
    """Add a BEFORE UPDATE trigger that aborts, on each append-only table."""
    if op.get_context().dialect.name == "sqlite":
        for table in TABLES:
            op.execute(
                f"CREATE TRIGGER {table}_append_only BEFORE UPDATE ON {table} "
                f"BEGIN SELECT RAISE(ABORT, '{table} are append-only: add a relabel instead'); END"
            )
        return
    op.execute(
        """
        CREATE FUNCTION spar_refuse_update() RETURNS trigger LANGUAGE plpgsql AS $$
        BEGIN
            RAISE EXCEPTION '% are append-only: add a relabel instead', TG_TABLE_NAME
                USING ERRCODE = 'integrity_constraint_violation';
        END
        $$
        """
    )
    for table in TABLES:
        op.execute(
            f"CREATE TRIGGER {table}_append_only BEFORE UPDATE ON {table} "
            "FOR EACH ROW EXECUTE FUNCTION spar_refuse_update()"
        )


def downgrade() -> None:
    """Drop the triggers (and the PostgreSQL function)."""
    sqlite = op.get_context().dialect.name == "sqlite"
    for table in TABLES:
        if sqlite:
            op.execute(f"DROP TRIGGER IF EXISTS {table}_append_only")
        else:
            op.execute(f"DROP TRIGGER IF EXISTS {table}_append_only ON {table}")
    if not sqlite:
        op.execute("DROP FUNCTION IF EXISTS spar_refuse_update()")
