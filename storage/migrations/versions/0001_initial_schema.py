"""Initial schema: every table of the preference store.

Longer than the ~400 lines a module may have, and kept whole on purpose: a migration is
history. Every database ever created ran exactly this file as revision 0001, so it is
never split, reordered or rewritten; later changes to the schema are new revisions.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-13 01:45:52.947264

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Upgrade schema."""

    op.create_table(
        "checkpoints",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("parent_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True),
        sa.Column("method", sa.String(length=32), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("path", sa.String(length=1024), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column(
            "status",
            sa.Enum(
                "candidate",
                "active",
                "retired",
                name="checkpoint_status",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("promoted_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["parent_id"],
            ["checkpoints.id"],
            name=op.f("fk_checkpoints_parent_id_checkpoints"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_checkpoints")),
        sa.UniqueConstraint("sha256", name=op.f("uq_checkpoints_sha256")),
    )
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.create_index(
            "uq_checkpoints_one_active",
            ["status"],
            unique=True,
            sqlite_where=sa.text("status = 'active'"),
            postgresql_where=sa.text("status = 'active'"),
        )

    op.create_table(
        "scenarios",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column(
            "kind",
            sa.Enum(
                "sim",
                "site",
                name="scenario_kind",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("preset", sa.String(length=32), nullable=True),
        sa.Column("river_seed", sa.Integer(), nullable=True),
        sa.Column("site_name", sa.String(length=128), nullable=True),
        sa.Column("origin_lat_deg", sa.Float(), nullable=True),
        sa.Column("origin_lon_deg", sa.Float(), nullable=True),
        sa.Column("origin_alt_m", sa.Float(), nullable=True),
        sa.Column("description", sa.Text(), nullable=True),
        sa.CheckConstraint(
            "(kind = 'sim' AND preset IS NOT NULL AND river_seed IS NOT NULL)"
            " OR (kind = 'site' AND site_name IS NOT NULL)",
            name=op.f("ck_scenarios_sim_or_site"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_scenarios")),
        sa.UniqueConstraint("name", name=op.f("uq_scenarios_name")),
    )
    op.create_table(
        "users",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column(
            "role",
            sa.Enum(
                "overseer",
                "annotator",
                "admin",
                name="role",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("password_hash", sa.String(length=255), nullable=True),
        sa.Column("disabled", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_users")),
        sa.UniqueConstraint("username", name=op.f("uq_users_username")),
    )
    op.create_table(
        "vehicles",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("description", sa.Text(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_vehicles")),
        sa.UniqueConstraint("name", name=op.f("uq_vehicles_name")),
    )
    op.create_table(
        "api_tokens",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("user_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("token_sha256", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["user_id"], ["users.id"], name=op.f("fk_api_tokens_user_id_users"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_api_tokens")),
        sa.UniqueConstraint("token_sha256", name=op.f("uq_api_tokens_token_sha256")),
    )
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_api_tokens_user_id"), ["user_id"], unique=False)

    op.create_table(
        "audit_events",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("actor_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True),
        sa.Column("action", sa.String(length=64), nullable=False),
        sa.Column("target", sa.String(length=128), nullable=True),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["actor_id"],
            ["users.id"],
            name=op.f("fk_audit_events_actor_id_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_events")),
    )
    with op.batch_alter_table("audit_events", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_audit_events_action"), ["action"], unique=False)

    op.create_table(
        "retrain_jobs",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column(
            "status",
            sa.Enum(
                "queued",
                "running",
                "succeeded",
                "failed",
                "cancelled",
                name="job_status",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("method", sa.String(length=32), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("sortie_ids", sa.JSON(), nullable=False),
        sa.Column(
            "base_checkpoint_id",
            sa.BigInteger().with_variant(sa.Integer(), "sqlite"),
            nullable=True,
        ),
        sa.Column("progress", sa.Float(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column(
            "requested_by_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True
        ),
        sa.Column("worker", sa.String(length=128), nullable=True),
        sa.Column(
            "result_checkpoint_id",
            sa.BigInteger().with_variant(sa.Integer(), "sqlite"),
            nullable=True,
        ),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "progress >= 0 AND progress <= 1", name=op.f("ck_retrain_jobs_progress_unit")
        ),
        sa.ForeignKeyConstraint(
            ["base_checkpoint_id"],
            ["checkpoints.id"],
            name=op.f("fk_retrain_jobs_base_checkpoint_id_checkpoints"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["requested_by_id"],
            ["users.id"],
            name=op.f("fk_retrain_jobs_requested_by_id_users"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["result_checkpoint_id"],
            ["checkpoints.id"],
            name=op.f("fk_retrain_jobs_result_checkpoint_id_checkpoints"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_retrain_jobs")),
    )
    with op.batch_alter_table("retrain_jobs", schema=None) as batch_op:
        batch_op.create_index("ix_retrain_jobs_status_id", ["status", "id"], unique=False)

    op.create_table(
        "sorties",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column(
            "vehicle_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False
        ),
        sa.Column(
            "scenario_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True
        ),
        sa.Column(
            "start_checkpoint_id",
            sa.BigInteger().with_variant(sa.Integer(), "sqlite"),
            nullable=True,
        ),
        sa.Column(
            "overseer_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True
        ),
        sa.Column("ic_seed", sa.Integer(), nullable=True),
        sa.Column("config", sa.JSON(), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column(
            "end_reason",
            sa.Enum(
                "Collision",
                "OutOfVolumeHorizontal",
                "OutOfVolumeVertical",
                "YawOverDeviation",
                "Idle",
                "MaxStepReached",
                "Success",
                name="end_reason",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=True,
        ),
        sa.Column("final_obs_bits", sa.LargeBinary(length=32), nullable=True),
        sa.Column("notes", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["overseer_id"],
            ["users.id"],
            name=op.f("fk_sorties_overseer_id_users"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["scenario_id"],
            ["scenarios.id"],
            name=op.f("fk_sorties_scenario_id_scenarios"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["start_checkpoint_id"],
            ["checkpoints.id"],
            name=op.f("fk_sorties_start_checkpoint_id_checkpoints"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicles.id"],
            name=op.f("fk_sorties_vehicle_id_vehicles"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_sorties")),
    )
    op.create_table(
        "checkpoint_sorties",
        sa.Column(
            "checkpoint_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False
        ),
        sa.Column(
            "sortie_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False
        ),
        sa.ForeignKeyConstraint(
            ["checkpoint_id"],
            ["checkpoints.id"],
            name=op.f("fk_checkpoint_sorties_checkpoint_id_checkpoints"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["sortie_id"],
            ["sorties.id"],
            name=op.f("fk_checkpoint_sorties_sortie_id_sorties"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("checkpoint_id", "sortie_id", name=op.f("pk_checkpoint_sorties")),
    )
    with op.batch_alter_table("checkpoint_sorties", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_checkpoint_sorties_sortie_id"), ["sortie_id"], unique=False
        )

    op.create_table(
        "failsafe_events",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("sortie_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True),
        sa.Column("t", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["sortie_id"],
            ["sorties.id"],
            name=op.f("fk_failsafe_events_sortie_id_sorties"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_failsafe_events")),
    )
    with op.batch_alter_table("failsafe_events", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_failsafe_events_sortie_id"), ["sortie_id"], unique=False
        )

    op.create_table(
        "steps",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column(
            "sortie_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False
        ),
        sa.Column("t", sa.Integer(), nullable=False),
        sa.Column("obs_bits", sa.LargeBinary(length=32), nullable=False),
        sa.Column("rgb_frame", sa.String(length=64), nullable=True),
        sa.Column("mask_frame", sa.String(length=64), nullable=True),
        sa.Column("x_m", sa.Float(), nullable=True),
        sa.Column("y_m", sa.Float(), nullable=True),
        sa.Column("z_m", sa.Float(), nullable=True),
        sa.Column("yaw_rad", sa.Float(), nullable=True),
        sa.Column("lat_deg", sa.Float(), nullable=True),
        sa.Column("lon_deg", sa.Float(), nullable=True),
        sa.Column("alt_m", sa.Float(), nullable=True),
        sa.Column("agent_action", sa.SmallInteger(), nullable=False),
        sa.Column("human_action", sa.SmallInteger(), nullable=True),
        sa.Column("executed_action", sa.SmallInteger(), nullable=False),
        sa.Column("branch_probs", sa.JSON(), nullable=True),
        sa.Column("agent_logp", sa.Float(), nullable=False),
        sa.Column("intervened", sa.Boolean(), nullable=False),
        sa.Column("label", sa.Float(), nullable=False),
        sa.Column("true_reward", sa.Float(), nullable=True),
        sa.Column("estimated_reward", sa.Float(), nullable=True),
        sa.Column(
            "checkpoint_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True
        ),
        sa.Column(
            "decided_by_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True
        ),
        sa.Column(
            "decision_source",
            sa.Enum(
                "human",
                "timeout",
                "auto",
                name="decision_source",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=True,
        ),
        sa.Column("decision_latency_ms", sa.Float(), nullable=True),
        sa.Column("done", sa.Boolean(), nullable=False),
        sa.Column(
            "end_reason",
            sa.Enum(
                "Collision",
                "OutOfVolumeHorizontal",
                "OutOfVolumeVertical",
                "YawOverDeviation",
                "Idle",
                "MaxStepReached",
                "Success",
                name="step_end_reason",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=True,
        ),
        sa.Column("excluded", sa.Boolean(), nullable=False),
        sa.Column("recorded_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "(intervened AND human_action IS NOT NULL AND executed_action = human_action)"
            " OR (NOT intervened AND executed_action = agent_action)",
            name=op.f("ck_steps_executed_matches_decision"),
        ),
        sa.CheckConstraint(
            "agent_action BETWEEN 0 AND 80", name=op.f("ck_steps_agent_action_in_space")
        ),
        sa.CheckConstraint(
            "executed_action BETWEEN 0 AND 80", name=op.f("ck_steps_executed_action_in_space")
        ),
        sa.CheckConstraint(
            "human_action IS NULL OR (human_action BETWEEN 0 AND 80)",
            name=op.f("ck_steps_human_action_in_space"),
        ),
        sa.CheckConstraint("t >= 0", name=op.f("ck_steps_t_non_negative")),
        sa.ForeignKeyConstraint(
            ["checkpoint_id"],
            ["checkpoints.id"],
            name=op.f("fk_steps_checkpoint_id_checkpoints"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["decided_by_id"],
            ["users.id"],
            name=op.f("fk_steps_decided_by_id_users"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["sortie_id"],
            ["sorties.id"],
            name=op.f("fk_steps_sortie_id_sorties"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_steps")),
        sa.UniqueConstraint("sortie_id", "t", name=op.f("uq_steps_sortie_id_t")),
    )
    with op.batch_alter_table("steps", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_steps_checkpoint_id"), ["checkpoint_id"], unique=False)

    op.create_table(
        "relabels",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("step_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column(
            "author_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False
        ),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("human_action", sa.SmallInteger(), nullable=True),
        sa.Column("intervened", sa.Boolean(), nullable=False),
        sa.Column("label", sa.Float(), nullable=False),
        sa.Column("excluded", sa.Boolean(), nullable=False),
        sa.CheckConstraint(
            "NOT intervened OR human_action IS NOT NULL",
            name=op.f("ck_relabels_intervened_has_human"),
        ),
        sa.CheckConstraint(
            "human_action IS NULL OR (human_action BETWEEN 0 AND 80)",
            name=op.f("ck_relabels_human_action_in_space"),
        ),
        sa.CheckConstraint("revision >= 1", name=op.f("ck_relabels_revision_positive")),
        sa.ForeignKeyConstraint(
            ["author_id"],
            ["users.id"],
            name=op.f("fk_relabels_author_id_users"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["step_id"], ["steps.id"], name=op.f("fk_relabels_step_id_steps"), ondelete="RESTRICT"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_relabels")),
        sa.UniqueConstraint("step_id", "revision", name=op.f("uq_relabels_step_id_revision")),
    )
    with op.batch_alter_table("relabels", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_relabels_step_id"), ["step_id"], unique=False)


def downgrade() -> None:
    """Downgrade schema."""

    with op.batch_alter_table("relabels", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_relabels_step_id"))

    op.drop_table("relabels")
    with op.batch_alter_table("steps", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_steps_checkpoint_id"))

    op.drop_table("steps")
    with op.batch_alter_table("failsafe_events", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_failsafe_events_sortie_id"))

    op.drop_table("failsafe_events")
    with op.batch_alter_table("checkpoint_sorties", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_checkpoint_sorties_sortie_id"))

    op.drop_table("checkpoint_sorties")
    op.drop_table("sorties")
    with op.batch_alter_table("retrain_jobs", schema=None) as batch_op:
        batch_op.drop_index("ix_retrain_jobs_status_id")

    op.drop_table("retrain_jobs")
    with op.batch_alter_table("audit_events", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_audit_events_action"))

    op.drop_table("audit_events")
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_api_tokens_user_id"))

    op.drop_table("api_tokens")
    op.drop_table("vehicles")
    op.drop_table("users")
    op.drop_table("scenarios")
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.drop_index(
            "uq_checkpoints_one_active",
            sqlite_where=sa.text("status = 'active'"),
            postgresql_where=sa.text("status = 'active'"),
        )

    op.drop_table("checkpoints")
