"""Retrain-job leases, attempts, priority and progress detail; the gate report of checkpoints.

A worker holds a claimed job under a lease it renews; a lease that runs out (the worker
was killed) lets another worker re-queue the job once and fail it the second time, which
needs the number of attempts. Online retrains are queued with a higher priority. The
validation gate's report is stored with the checkpoint it judged.

Revision ID: 0005
Revises: 0004
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | Sequence[str] | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add the lease columns to retrain_jobs and gate_report to checkpoints."""
    with op.batch_alter_table("retrain_jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("attempts", sa.Integer(), server_default="0", nullable=False))
        batch_op.add_column(sa.Column("priority", sa.Integer(), server_default="0", nullable=False))
        batch_op.add_column(
            sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True)
        )
        batch_op.add_column(sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("detail", sa.JSON(), nullable=True))
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.add_column(sa.Column("gate_report", sa.JSON(), nullable=True))


def downgrade() -> None:
    """Drop them again (leases and gate reports are lost; jobs and checkpoints stay)."""
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.drop_column("gate_report")
    with op.batch_alter_table("retrain_jobs", schema=None) as batch_op:
        for column in ("detail", "heartbeat_at", "lease_expires_at", "priority", "attempts"):
            batch_op.drop_column(column)
