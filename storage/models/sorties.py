"""Sorties (one episode each), their decided steps, and append-only relabels of steps."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    SmallInteger,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from core.end_reasons import EndReason
from storage.models.base import Base, BigId, UtcDateTime, str_enum, utcnow


class DecisionSource(StrEnum):
    """Who settled a step.

    ``HUMAN``: an overseer in the console. ``SCRIPTED``: the scripted overseer (the
    console's auto mode, benchmarks). ``TIMEOUT``: nobody answered in time and the gate
    settled it. ``AUTO``: no overseer at all, the proposal executed unreviewed.
    """

    HUMAN = "human"
    TIMEOUT = "timeout"
    AUTO = "auto"
    SCRIPTED = "scripted"  # migration 0003


def _joint_action_check(column: str, *, nullable: bool = False) -> CheckConstraint:
    condition = f"{column} BETWEEN 0 AND 80"
    if nullable:
        condition = f"{column} IS NULL OR ({condition})"
    return CheckConstraint(condition, name=f"{column}_in_space")


class Sortie(Base):
    __tablename__ = "sorties"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    vehicle_id: Mapped[int] = mapped_column(ForeignKey("vehicles.id", ondelete="RESTRICT"))
    scenario_id: Mapped[int | None] = mapped_column(ForeignKey("scenarios.id", ondelete="RESTRICT"))
    start_checkpoint_id: Mapped[int | None] = mapped_column(
        ForeignKey("checkpoints.id", ondelete="RESTRICT")
    )
    overseer_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    ic_seed: Mapped[int | None] = mapped_column(Integer)  # initial-condition seed (sim)
    config: Mapped[dict[str, Any] | None] = mapped_column(JSON)  # switches, gate mode, ...
    started_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    end_reason: Mapped[EndReason | None] = mapped_column(str_enum(EndReason, "end_reason"))
    # The observation after the last step: offline-RL formats need T+1 observations.
    final_obs_bits: Mapped[bytes | None] = mapped_column(LargeBinary(32))
    notes: Mapped[str | None] = mapped_column(Text)
    # The server process that flies it while it is open (migration 0009); its lease says
    # whether it still does.
    # A soft reference to console_servers.id (no foreign key: see migration 0009).
    owner_server_id: Mapped[str | None] = mapped_column(String(96), index=True)


class Step(Base):
    __tablename__ = "steps"
    __table_args__ = (
        UniqueConstraint("sortie_id", "t"),
        CheckConstraint("t >= 0", name="t_non_negative"),
        _joint_action_check("agent_action"),
        _joint_action_check("human_action", nullable=True),
        _joint_action_check("executed_action"),
        CheckConstraint(
            "(intervened AND human_action IS NOT NULL AND executed_action = human_action)"
            " OR (NOT intervened AND executed_action = agent_action)"
            # An answered query (0007) flies the demonstrated motion, not as an override.
            " OR (query_answer = 'demonstrated' AND NOT intervened"
            " AND human_action IS NOT NULL AND executed_action = human_action)",
            name="executed_matches_decision",
        ),
        CheckConstraint(
            "query_probability > 0 AND query_probability <= 1", name="query_probability"
        ),
        CheckConstraint("query_answer IN ('demonstrated', 'skipped')", name="query_answer"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    sortie_id: Mapped[int] = mapped_column(ForeignKey("sorties.id", ondelete="RESTRICT"))
    t: Mapped[int] = mapped_column(Integer)
    obs_bits: Mapped[bytes] = mapped_column(LargeBinary(32))  # np.packbits of the 256-bit grid
    rgb_frame: Mapped[str | None] = mapped_column(String(64))  # sha256 in the frame store
    mask_frame: Mapped[str | None] = mapped_column(String(64))
    # Pose in local metres (x, y, z, yaw) and geodetic when known (field flights).
    x_m: Mapped[float | None] = mapped_column(Float)
    y_m: Mapped[float | None] = mapped_column(Float)
    z_m: Mapped[float | None] = mapped_column(Float)
    yaw_rad: Mapped[float | None] = mapped_column(Float)
    lat_deg: Mapped[float | None] = mapped_column(Float)
    lon_deg: Mapped[float | None] = mapped_column(Float)
    alt_m: Mapped[float | None] = mapped_column(Float)
    # Actions as joint indices 0..80 (core.actions.action_to_index).
    agent_action: Mapped[int] = mapped_column(SmallInteger)
    human_action: Mapped[int | None] = mapped_column(SmallInteger)
    executed_action: Mapped[int] = mapped_column(SmallInteger)
    branch_probs: Mapped[list[float] | None] = mapped_column(JSON)  # 4 branches x 3
    agent_logp: Mapped[float] = mapped_column(Float, default=0.0)
    intervened: Mapped[bool] = mapped_column(Boolean)
    label: Mapped[float] = mapped_column(Float, default=0.0)
    true_reward: Mapped[float | None] = mapped_column(Float)
    estimated_reward: Mapped[float | None] = mapped_column(Float)
    checkpoint_id: Mapped[int | None] = mapped_column(
        ForeignKey("checkpoints.id", ondelete="RESTRICT"), index=True
    )
    decided_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    decision_source: Mapped[DecisionSource | None] = mapped_column(
        str_enum(DecisionSource, "decision_source")
    )
    decision_latency_ms: Mapped[float | None] = mapped_column(Float)
    done: Mapped[bool] = mapped_column(Boolean, default=False)
    end_reason: Mapped[EndReason | None] = mapped_column(str_enum(EndReason, "step_end_reason"))
    excluded: Mapped[bool] = mapped_column(Boolean, default=False)
    recorded_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    # The step was asked as a query (migration 0007): the rule, its score, the inclusion
    # probability (the label's weight is 1 / it), the answer, ask shown -> answer sent.
    # Who answered is ``decided_by_id``. All None on a step nobody asked.
    query_rule: Mapped[str | None] = mapped_column(String(16))
    query_score: Mapped[float | None] = mapped_column(Float)
    query_probability: Mapped[float | None] = mapped_column(Float)
    query_answer: Mapped[str | None] = mapped_column(String(16))
    query_latency_ms: Mapped[float | None] = mapped_column(Float)


class Relabel(Base):
    """One revision of a step's decision; rows are only ever added (see storage.relabels)."""

    __tablename__ = "relabels"
    __table_args__ = (
        UniqueConstraint("step_id", "revision"),
        CheckConstraint("revision >= 1", name="revision_positive"),
        _joint_action_check("human_action", nullable=True),
        CheckConstraint("NOT intervened OR human_action IS NOT NULL", name="intervened_has_human"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    step_id: Mapped[int] = mapped_column(ForeignKey("steps.id", ondelete="RESTRICT"), index=True)
    revision: Mapped[int] = mapped_column(Integer)
    author_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="RESTRICT"))
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    reason: Mapped[str] = mapped_column(Text)
    human_action: Mapped[int | None] = mapped_column(SmallInteger)
    intervened: Mapped[bool] = mapped_column(Boolean)
    label: Mapped[float] = mapped_column(Float, default=0.0)
    excluded: Mapped[bool] = mapped_column(Boolean, default=False)


class SortieDeletionPermit(Base):
    """A sortie being deleted, inside ``storage.sorties.delete_sortie``'s transaction only.

    The DELETE triggers on steps and relabels (migration 0004) let a row go only while
    its sortie has a permit; the permit is removed before that transaction commits, so
    no other connection ever sees one.
    """

    __tablename__ = "sortie_deletion_permits"

    # No foreign key: the sortie row itself is deleted before the permit.
    sortie_id: Mapped[int] = mapped_column(BigId, primary_key=True, autoincrement=False)
