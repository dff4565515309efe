"""Sortie ownership: console servers under leases, and the server that owns each sortie.

Several ``spar serve`` processes can share one store. Each registers a row in
``console_servers`` and renews its lease by a heartbeat; an open sortie names its owner in
``sorties.owner_server_id``. A sortie whose owner's lease ran out is ended by any other
server (``storage.server_leases.reap_orphaned_sorties``). Sorties from before this
revision have no owner: those still open are orphans, closed at the next start as before.

Revision ID: 0009
Revises: 0008
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | Sequence[str] | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add the servers' table and each sortie's owner."""
    op.create_table(
        "console_servers",
        sa.Column("id", sa.String(96), nullable=False),
        sa.Column("url", sa.String(512), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("stopped_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id", name="pk_console_servers"),
    )
    # A plain column and index, no foreign key: the owner is a soft reference (a server's
    # row may be pruned while its ended sorties stay), and SQLite can then add and drop it
    # in place instead of rebuilding the sorties table under its steps' foreign keys.
    op.add_column("sorties", sa.Column("owner_server_id", sa.String(96), nullable=True))
    op.create_index("ix_sorties_owner_server_id", "sorties", ["owner_server_id"])


def downgrade() -> None:
    """Drop them again (who owned which sortie is lost; the sorties stay)."""
    op.drop_index("ix_sorties_owner_server_id", table_name="sorties")
    op.drop_column("sorties", "owner_server_id")
    op.drop_table("console_servers")
