"""The runner's write path: a sortie opened, each decided step committed, the sortie closed.

``record_step`` returns only after its transaction has committed, so the runner sends the
command it records afterwards: a crash between the two loses a command, never a record.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, cast

import numpy as np
from sqlalchemy import Connection, Engine, Insert, Table, bindparam, insert, select, update
from sqlalchemy.exc import IntegrityError

from core.actions import Action
from core.end_reasons import EndReason
from storage.codec import (
    check_finite,
    encode_action,
    encode_branch_probs,
    encode_optional_action,
    pack_obs,
)
from storage.errors import InvalidRecordError, SortieClosedError, UnknownSortieError
from storage.frames import FrameStore
from storage.group_commit import GroupCommit
from storage.models import DecisionSource, Sortie, Step
from storage.models.base import utcnow


@dataclass(frozen=True)
class Pose:
    """Local pose in metres and radians (the simulator's and the vehicle's local frame)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


@dataclass(frozen=True)
class GeoPosition:
    """WGS-84 position when known (field flights)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class StepRecord:
    """Everything the runner knows about one decided step, before the command is sent."""

    t: int
    obs: np.ndarray  # (256,) 0/1 patch grid
    agent_action: Action | Sequence[int]
    executed_action: Action | Sequence[int]
    intervened: bool
    human_action: Action | Sequence[int] | None = None
    branch_probs: Sequence[float] | np.ndarray | None = None  # 4 branches x 3
    agent_logp: float = 0.0
    label: float = 0.0
    true_reward: float | None = None
    estimated_reward: float | None = None
    pose: Pose | None = None
    geo: GeoPosition | None = None
    rgb_frame: str | None = None  # sha256 from FrameStore.put_rgb
    mask_frame: str | None = None  # sha256 from FrameStore.put_mask
    checkpoint_id: int | None = None
    decided_by_id: int | None = None
    decision_source: DecisionSource | None = None
    decision_latency_ms: float | None = None
    done: bool = False
    end_reason: EndReason | None = None
    excluded: bool = False
    query: QueryRecord | None = None  # the step was asked as a query


QUERY_ANSWERS = ("demonstrated", "skipped")


@dataclass(frozen=True, kw_only=True)
class QueryRecord:
    """A step asked as a query: the rule, its score, its inclusion probability, the answer
    ('demonstrated': ``human_action`` flew; 'skipped': decided as usual), its latency."""

    rule: str
    score: float
    probability: float
    answer: str
    latency_ms: float | None = None


def _query_columns(step: StepRecord) -> dict[str, Any]:
    """The query's columns (all None when the step was not asked); raises when invalid."""
    q = step.query
    if q is None:
        return dict.fromkeys(
            ("query_rule", "query_score", "query_probability", "query_answer", "query_latency_ms")
        )
    if not isinstance(q.rule, str) or not 0 < len(q.rule) <= 16:
        raise InvalidRecordError(f"step t={step.t}: a query's rule is 1-16 characters")
    if q.answer not in QUERY_ANSWERS:
        raise InvalidRecordError(f"step t={step.t}: a query's answer is one of {QUERY_ANSWERS}")
    probability = check_finite(q.probability, "query probability")
    if probability is None or not 0.0 < probability <= 1.0:
        raise InvalidRecordError(f"step t={step.t}: inclusion probability must be in (0, 1]")
    if q.answer == "demonstrated" and (step.intervened or step.human_action is None):
        raise InvalidRecordError(
            f"step t={step.t}: an answered query has the demonstrated motion and no override"
        )
    return {
        "query_rule": q.rule,
        "query_score": check_finite(q.score, "query score"),
        "query_probability": probability,
        "query_answer": q.answer,
        "query_latency_ms": check_finite(q.latency_ms, "query latency"),
    }


def step_row(sortie_id: int, step: StepRecord) -> dict[str, Any]:
    """Validate a step and turn it into column values; raises ``InvalidRecordError``."""
    if step.t < 0:
        raise InvalidRecordError(f"step index t must be >= 0, got {step.t}")
    agent = encode_action(step.agent_action, "agent action")
    human = encode_optional_action(step.human_action, "human action")
    executed = encode_action(step.executed_action, "executed action")
    if step.intervened and human is None:
        raise InvalidRecordError(f"step t={step.t}: an intervened step needs the human action")
    query = _query_columns(step)
    flies_human = step.intervened or query["query_answer"] == "demonstrated"
    expected, who = (human, "human's") if flies_human else (agent, "agent's")
    if executed != expected:
        raise InvalidRecordError(
            f"step t={step.t}: the executed action must be the {who} (a^e = a^h if m else a^a)"
        )
    end_reason = EndReason(step.end_reason) if step.end_reason is not None else None
    pose, geo = step.pose, step.geo
    return {
        "sortie_id": sortie_id,
        "t": int(step.t),
        "obs_bits": pack_obs(step.obs),
        "rgb_frame": step.rgb_frame,
        "mask_frame": step.mask_frame,
        "x_m": check_finite(pose.x_m, "x_m") if pose else None,
        "y_m": check_finite(pose.y_m, "y_m") if pose else None,
        "z_m": check_finite(pose.z_m, "z_m") if pose else None,
        "yaw_rad": check_finite(pose.yaw_rad, "yaw_rad") if pose else None,
        "lat_deg": check_finite(geo.lat_deg, "lat_deg") if geo else None,
        "lon_deg": check_finite(geo.lon_deg, "lon_deg") if geo else None,
        "alt_m": check_finite(geo.alt_m, "alt_m") if geo else None,
        "agent_action": agent,
        "human_action": human,
        "executed_action": executed,
        "branch_probs": encode_branch_probs(step.branch_probs),
        "agent_logp": check_finite(step.agent_logp, "agent_logp"),
        "intervened": bool(step.intervened),
        "label": check_finite(step.label, "label"),
        "true_reward": check_finite(step.true_reward, "true_reward"),
        "estimated_reward": check_finite(step.estimated_reward, "estimated_reward"),
        "checkpoint_id": step.checkpoint_id,
        "decided_by_id": step.decided_by_id,
        "decision_source": DecisionSource(step.decision_source) if step.decision_source else None,
        "decision_latency_ms": check_finite(step.decision_latency_ms, "decision_latency_ms"),
        "done": bool(step.done),
        "end_reason": end_reason,
        "excluded": bool(step.excluded),
        "recorded_at": utcnow(),
        **query,
    }


class SortieRecorder:
    """Writes sorties and their steps, one committed transaction per step."""

    def __init__(self, engine: Engine, frames: FrameStore | None = None) -> None:
        self.engine = engine
        self.frames = frames
        # SQLite has one writer: steps recorded at the same time (several sorties) share
        # a commit. PostgreSQL inserts do not wait for each other: one commit each.
        self._group = GroupCommit(engine) if engine.dialect.name == "sqlite" else None
        steps = cast(Table, Step.__table__)
        self._insert_steps = insert(steps).returning(steps.c.id, sort_by_parameter_order=True)
        self._insert_step_if_open = _insert_if_sortie_open(steps)

    def start_sortie(
        self,
        *,
        vehicle_id: int,
        scenario_id: int | None = None,
        start_checkpoint_id: int | None = None,
        overseer_id: int | None = None,
        ic_seed: int | None = None,
        config: dict[str, Any] | None = None,
        started_at: datetime | None = None,
        notes: str | None = None,
        owner_server_id: str | None = None,
    ) -> int:
        """Open a sortie; returns its id. Unknown vehicle/scenario/checkpoint is refused.

        ``owner_server_id``: the console server that flies it (``storage.server_leases``),
        written in the same INSERT so that no other server ever sees it without an owner.
        """
        values = {
            "vehicle_id": vehicle_id,
            "scenario_id": scenario_id,
            "start_checkpoint_id": start_checkpoint_id,
            "overseer_id": overseer_id,
            "ic_seed": ic_seed,
            "config": config,
            "started_at": started_at or utcnow(),
            "notes": notes,
        }
        if owner_server_id is not None:  # named only when given: tools that record without
            values["owner_server_id"] = owner_server_id  # a server (older schemas too) omit it
        try:
            with self.engine.begin() as conn:
                result = conn.execute(insert(Sortie).values(**values))
                key = result.inserted_primary_key  # None only for a statement that is no insert
                assert key is not None
                return int(key[0])
        except IntegrityError as exc:
            raise InvalidRecordError(
                "sortie refused: vehicle, scenario, checkpoint or overseer does not exist"
                f" ({_first_line(exc)})"
            ) from exc

    def record_step(
        self,
        sortie_id: int,
        step: StepRecord,
        *,
        rgb: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> int:
        """Commit one step (frames written first when given); returns the step id.

        The runner's hot path: one statement that inserts only if the sortie exists and is
        open, so a step costs a single round trip and a single commit (on SQLite, shared
        with the steps other threads record at the same time: ``GroupCommit``).
        """
        row = step_row(sortie_id, step)
        if rgb is not None or mask is not None:
            row.update(self._store_frames(rgb, mask))

        def insert(conn: Connection) -> int:
            step_id = conn.execute(self._insert_step_if_open, row).scalar()
            if step_id is None:
                _require_open_sortie(conn, sortie_id)  # raises, saying which
                raise UnknownSortieError(f"sortie {sortie_id} does not exist")
            return int(step_id)

        try:
            if self._group is not None:
                return self._group.run(insert)
            with self.engine.begin() as conn:
                return insert(conn)
        except IntegrityError as exc:
            raise InvalidRecordError(
                f"step refused for sortie {sortie_id}: {_integrity_reason(exc)}"
            ) from exc

    def record_steps(
        self,
        sortie_id: int,
        steps: Sequence[StepRecord],
        *,
        rgbs: Sequence[np.ndarray | None] | None = None,
        masks: Sequence[np.ndarray | None] | None = None,
    ) -> list[int]:
        """Commit several steps in one transaction (imports, batched logging): all or none.

        Frame files are written before the transaction, so a committed step never points
        at a missing file; a refused step may leave its (content-addressed) files behind.
        """
        if not steps:
            return []
        for name, frames in (("rgbs", rgbs), ("masks", masks)):
            if frames is not None and len(frames) != len(steps):
                raise InvalidRecordError(f"{len(steps)} steps but {len(frames)} {name}")
        rows = [step_row(sortie_id, s) for s in steps]  # validate everything before writing
        for i, row in enumerate(rows):
            rgb = rgbs[i] if rgbs is not None else None
            mask = masks[i] if masks is not None else None
            if rgb is not None or mask is not None:
                row.update(self._store_frames(rgb, mask))
        try:
            with self.engine.begin() as conn:
                _require_open_sortie(conn, sortie_id)
                # One prebuilt statement with bound parameters: compiled once and cached,
                # which matters at 1000+ steps/s (``.values(**row)`` rebuilds it per row).
                result = conn.execute(self._insert_steps, rows)
                return [int(step_id) for step_id in result.scalars()]
        except IntegrityError as exc:
            raise InvalidRecordError(
                f"step refused for sortie {sortie_id}: {_integrity_reason(exc)}"
            ) from exc

    def end_sortie(
        self,
        sortie_id: int,
        *,
        end_reason: EndReason | None,
        final_obs: np.ndarray | None = None,
        ended_at: datetime | None = None,
        notes: str | None = None,
    ) -> None:
        """Close a sortie with why it ended and the observation after its last step.

        ``notes`` says why a sortie that did not end as an episode was closed (stopped by
        an overseer, server shutdown); it replaces the sortie's notes when given.
        """
        values: dict[str, Any] = {
            "ended_at": ended_at or utcnow(),
            "end_reason": EndReason(end_reason) if end_reason is not None else None,
            "final_obs_bits": pack_obs(final_obs) if final_obs is not None else None,
        }
        if notes is not None:
            values["notes"] = notes
        with self.engine.begin() as conn:
            _require_open_sortie(conn, sortie_id)
            conn.execute(update(Sortie).where(Sortie.id == sortie_id).values(**values))

    def _store_frames(self, rgb: np.ndarray | None, mask: np.ndarray | None) -> dict[str, str]:
        if self.frames is None:
            raise InvalidRecordError("frames were given but this recorder has no frame store")
        refs = {}
        if rgb is not None:
            refs["rgb_frame"] = self.frames.put_rgb(rgb)
        if mask is not None:
            refs["mask_frame"] = self.frames.put_mask(mask)
        return refs


def _insert_if_sortie_open(steps: Table) -> Insert:
    """INSERT INTO steps SELECT <bound values> WHERE the sortie exists and has not ended."""
    sorties = cast(Table, Sortie.__table__)
    columns = [c for c in steps.c if c.name != "id"]
    values = [bindparam(c.name, type_=c.type) for c in columns]
    is_open = (
        select(sorties.c.id)
        .where(sorties.c.id == bindparam("sortie_id"), sorties.c.ended_at.is_(None))
        .exists()
    )
    return insert(steps).from_select(columns, select(*values).where(is_open)).returning(steps.c.id)


def _require_open_sortie(conn: Connection, sortie_id: int) -> None:
    # A Core statement on the table, not the ORM entity: it compiles once and is cached,
    # which keeps this check at tens of microseconds on the per-step path.
    sorties = cast(Table, Sortie.__table__)
    row = conn.execute(select(sorties.c.ended_at).where(sorties.c.id == sortie_id)).first()
    if row is None:
        raise UnknownSortieError(f"sortie {sortie_id} does not exist")
    if row.ended_at is not None:
        raise SortieClosedError(f"sortie {sortie_id} has ended; it takes no more steps")


def _integrity_reason(exc: IntegrityError) -> str:
    text = _first_line(exc).lower()
    if "unique" in text or "duplicate" in text:
        return "a step with this t is already recorded"
    if "foreign key" in text:
        return "it references a checkpoint or user that does not exist"
    return _first_line(exc)


def _first_line(exc: IntegrityError) -> str:
    return str(exc.orig).strip().splitlines()[0] if exc.orig else str(exc)
