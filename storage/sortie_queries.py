"""The sortie list as the console filters it, with per-sortie step counts and totals."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import Select, and_, exists, func, select
from sqlalchemy.orm import Session

from storage.models import Sortie, Step, Vehicle


@dataclass(frozen=True)
class SortieSummary:
    """A sortie row with what its steps add up to."""

    sortie: Sortie
    vehicle: str | None
    steps: int
    interventions: int
    reward: float | None


@dataclass(frozen=True)
class SortieFilter:
    """Filters of the annotator's list; None means "any"."""

    since: datetime | None = None
    until: datetime | None = None
    vehicle: str | None = None
    checkpoint_id: int | None = None
    has_interventions: bool | None = None
    open_only: bool | None = None  # True: not ended; False: ended


def _filtered(stmt: Select[tuple[int]], f: SortieFilter) -> Select[tuple[int]]:
    if f.since is not None:
        stmt = stmt.where(Sortie.started_at >= f.since)
    if f.until is not None:
        stmt = stmt.where(Sortie.started_at <= f.until)
    if f.vehicle is not None:
        stmt = stmt.where(
            Sortie.vehicle_id.in_(select(Vehicle.id).where(Vehicle.name == f.vehicle))
        )
    if f.checkpoint_id is not None:
        used = exists().where(
            and_(Step.sortie_id == Sortie.id, Step.checkpoint_id == f.checkpoint_id)
        )
        stmt = stmt.where((Sortie.start_checkpoint_id == f.checkpoint_id) | used)
    if f.has_interventions is not None:
        any_override = exists().where(and_(Step.sortie_id == Sortie.id, Step.intervened.is_(True)))
        stmt = stmt.where(any_override if f.has_interventions else ~any_override)
    if f.open_only is not None:
        stmt = stmt.where(Sortie.ended_at.is_(None) if f.open_only else Sortie.ended_at.isnot(None))
    return stmt


def search_sorties(
    session: Session, f: SortieFilter, *, limit: int, offset: int
) -> tuple[list[SortieSummary], int]:
    """A page of sorties (newest first) matching ``f``, and how many match in all."""
    total = int(session.scalar(_filtered(select(func.count(Sortie.id)), f)) or 0)
    ids: list[int] = list(
        session.scalars(
            _filtered(select(Sortie.id), f).order_by(Sortie.id.desc()).limit(limit).offset(offset)
        )
    )
    return summaries(session, ids), total


def summaries(session: Session, sortie_ids: Sequence[int]) -> list[SortieSummary]:
    """Summaries of these sorties, in the order given (unknown ids are skipped)."""
    if not sortie_ids:
        return []
    totals = {
        row.sortie_id: row
        for row in session.execute(
            select(
                Step.sortie_id,
                func.count(Step.id).label("steps"),
                func.coalesce(func.sum(func.cast(Step.intervened, Step.t.type)), 0).label("iv"),
                func.sum(Step.true_reward).label("reward"),
            )
            .where(Step.sortie_id.in_(sortie_ids))
            .group_by(Step.sortie_id)
        )
    }
    rows = session.execute(
        select(Sortie, Vehicle.name)
        .join(Vehicle, Vehicle.id == Sortie.vehicle_id)
        .where(Sortie.id.in_(sortie_ids))
    ).all()
    by_id = {s.id: (s, name) for s, name in rows}
    out = []
    for sid in sortie_ids:
        if sid not in by_id:
            continue
        sortie, name = by_id[sid]
        t = totals.get(sid)
        out.append(
            SortieSummary(
                sortie=sortie,
                vehicle=name,
                steps=int(t.steps) if t else 0,
                interventions=int(t.iv) if t else 0,
                reward=float(t.reward) if t is not None and t.reward is not None else None,
            )
        )
    return out
