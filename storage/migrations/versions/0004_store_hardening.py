"""Store hardening: tokens that expire, and no DELETE of steps or relabels but a sortie's.

- ``api_tokens`` gains ``expires_at`` (NOT NULL) and ``last_used_at``. A token issued
  before this revision expires ``DEFAULT_LIFETIME`` after it was created, like a new one.
- ``sortie_deletion_permits``: the sortie that ``storage.sorties.delete_sortie`` is
  deleting, present only inside that function's transaction.
- BEFORE DELETE triggers on ``steps`` and ``relabels`` refuse a row unless its sortie
  holds a permit and no checkpoint was trained on that sortie; on PostgreSQL a BEFORE
  TRUNCATE trigger refuses TRUNCATE (which skips row triggers). Together with 0002's
  UPDATE triggers the two tables are append-only for everything but a sortie's deletion.

Revision ID: 0004
Revises: 0003
"""

from collections.abc import Sequence
from datetime import UTC, timedelta

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Fixed here, not imported from storage.users: a migration must keep meaning what it
# meant when it was written, whatever the code's default becomes later.
DEFAULT_LIFETIME = timedelta(days=30)
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
REFUSAL = "%s are append-only: delete the whole sortie through storage.sorties.delete_sortie"
TRAINED = "a checkpoint was trained on this sortie: its %s cannot be deleted"

# For each table: how to find the row's sortie from OLD.
SORTIE_OF = {
    "steps": "OLD.sortie_id",
    "relabels": "(SELECT s.sortie_id FROM steps s WHERE s.id = OLD.step_id)",
}


def upgrade() -> None:
    """Token expiry and last use, the permit table, the DELETE (and TRUNCATE) triggers."""
    _add_token_times()
    op.create_table(
        "sortie_deletion_permits",
        sa.Column("sortie_id", BigId, autoincrement=False, nullable=False),
        sa.PrimaryKeyConstraint("sortie_id", name=op.f("pk_sortie_deletion_permits")),
    )
    if op.get_context().dialect.name == "sqlite":
        _sqlite_delete_triggers()
    else:
        _postgres_delete_triggers()


def downgrade() -> None:
    """Drop the triggers, the permit table and the token columns."""
    sqlite = op.get_context().dialect.name == "sqlite"
    for table in SORTIE_OF:
        if sqlite:
            op.execute(f"DROP TRIGGER IF EXISTS {table}_delete_guard")
        else:
            op.execute(f"DROP TRIGGER IF EXISTS {table}_delete_guard ON {table}")
            op.execute(f"DROP TRIGGER IF EXISTS {table}_no_truncate ON {table}")
            op.execute(f"DROP FUNCTION IF EXISTS spar_guard_{table}_delete()")
    if not sqlite:
        op.execute("DROP FUNCTION IF EXISTS spar_refuse_truncate()")
    op.drop_table("sortie_deletion_permits")
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.drop_column("last_used_at")
        batch_op.drop_column("expires_at")


def _add_token_times() -> None:
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.add_column(sa.Column("expires_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("last_used_at", sa.DateTime(timezone=True), nullable=True))
    # In Python rather than SQL date arithmetic, which the two backends spell differently.
    tokens = sa.table(
        "api_tokens",
        sa.column("id", BigId),
        sa.column("created_at", sa.DateTime(timezone=True)),
        sa.column("expires_at", sa.DateTime(timezone=True)),
    )
    conn = op.get_bind()
    for token_id, created_at in conn.execute(sa.select(tokens.c.id, tokens.c.created_at)).all():
        # SQLite hands back naive UTC (it keeps no zone); PostgreSQL an aware time.
        created = created_at if created_at.tzinfo else created_at.replace(tzinfo=UTC)
        conn.execute(
            tokens.update()
            .where(tokens.c.id == token_id)
            .values(expires_at=created + DEFAULT_LIFETIME)
        )
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.alter_column(
            "expires_at", existing_type=sa.DateTime(timezone=True), nullable=False
        )


def _sqlite_delete_triggers() -> None:
    for table, sortie in SORTIE_OF.items():
        op.execute(
            f"CREATE TRIGGER {table}_delete_guard BEFORE DELETE ON {table} BEGIN "
            f"SELECT RAISE(ABORT, '{REFUSAL % table}') WHERE NOT EXISTS "
            f"(SELECT 1 FROM sortie_deletion_permits p WHERE p.sortie_id = {sortie}); "
            f"SELECT RAISE(ABORT, '{TRAINED % table}') WHERE EXISTS "
            f"(SELECT 1 FROM checkpoint_sorties c WHERE c.sortie_id = {sortie}); END"
        )


def _postgres_delete_triggers() -> None:
    for table, sortie in SORTIE_OF.items():
        op.execute(
            f"""
            CREATE FUNCTION spar_guard_{table}_delete() RETURNS trigger LANGUAGE plpgsql AS $$
            DECLARE
                sortie bigint := {sortie};
            BEGIN
                IF NOT EXISTS (
                    SELECT 1 FROM sortie_deletion_permits p WHERE p.sortie_id = sortie
                ) THEN
                    RAISE EXCEPTION '{REFUSAL % table}'
                        USING ERRCODE = 'integrity_constraint_violation';
                END IF;
                IF EXISTS (SELECT 1 FROM checkpoint_sorties c WHERE c.sortie_id = sortie) THEN
                    RAISE EXCEPTION '{TRAINED % table}'
                        USING ERRCODE = 'integrity_constraint_violation';
                END IF;
                RETURN OLD;
            END
            $$
            """
        )
        op.execute(
            f"CREATE TRIGGER {table}_delete_guard BEFORE DELETE ON {table} "
            f"FOR EACH ROW EXECUTE FUNCTION spar_guard_{table}_delete()"
        )
    op.execute(
        """
        CREATE FUNCTION spar_refuse_truncate() RETURNS trigger LANGUAGE plpgsql AS $$
        BEGIN
            RAISE EXCEPTION '% are append-only: TRUNCATE is refused', TG_TABLE_NAME
                USING ERRCODE = 'integrity_constraint_violation';
        END
        $$
        """
    )
    for table in SORTIE_OF:
        op.execute(
            f"CREATE TRIGGER {table}_no_truncate BEFORE TRUNCATE ON {table} "
            "FOR EACH STATEMENT EXECUTE FUNCTION spar_refuse_truncate()"
        )
