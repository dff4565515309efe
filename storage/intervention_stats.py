"""Intervention rates from the stored steps, per sortie and per checkpoint.

Whether the drone gets better shows as fewer interventions per reviewed step. A step
counts as reviewed when someone decided it: an overseer in the console (``human``) or
the scripted overseer (``scripted``). Unreviewed steps (``auto``: no overseer at all;
``timeout``: nobody answered) cannot have been corrected, so they stay out of the rate
and are reported beside it. The flags are as recorded in flight (relabels are the
annotators' later view and do not change what the overseer had to do).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from storage.models import Checkpoint, Sortie, Step
from storage.models.sorties import DecisionSource

REVIEWED_SOURCES = (DecisionSource.HUMAN, DecisionSource.SCRIPTED)


@dataclass
class RateCount:
    """Steps of one group: all of them, the reviewed ones and the interventions among those."""

    steps: int = 0
    reviewed_steps: int = 0
    interventions: int = 0

    @property
    def rate(self) -> float | None:
        """Interventions per reviewed step (None with no reviewed step)."""
        return self.interventions / self.reviewed_steps if self.reviewed_steps else None

    def add(self, steps: int, reviewed: int, interventions: int) -> None:
        self.steps += steps
        self.reviewed_steps += reviewed
        self.interventions += interventions


@dataclass
class SortieRate(RateCount):
    """One sortie's rate, and the same split by the checkpoint that proposed each step."""

    sortie_id: int = 0
    started_at: datetime | None = None
    ended: bool = False
    by_checkpoint: dict[int | None, RateCount] = field(default_factory=dict)


@dataclass
class CheckpointRate(RateCount):
    """One checkpoint's rate over every step it proposed, in how many sorties."""

    checkpoint_id: int | None = None
    method: str | None = None
    sorties: int = 0


@dataclass(frozen=True)
class InterventionRates:
    """Per sortie (the latest ones, oldest first) and per checkpoint (by id)."""

    sorties: list[SortieRate]
    checkpoints: list[CheckpointRate]


def intervention_rates(session: Session, *, last_sorties: int = 50) -> InterventionRates:
    """Rates of the ``last_sorties`` most recent sorties with steps, and of every checkpoint
    over the steps of those same sorties (so both views count the same steps)."""
    if last_sorties < 1:
        raise ValueError(f"last_sorties must be >= 1, got {last_sorties}")
    with_steps = select(Step.sortie_id).distinct().subquery()
    recent = list(
        session.scalars(
            select(Sortie.id)
            .where(Sortie.id.in_(select(with_steps.c.sortie_id)))
            .order_by(Sortie.id.desc())
            .limit(last_sorties)
        )
    )
    if not recent:
        return InterventionRates([], [])
    reviewed = Step.decision_source.in_(REVIEWED_SOURCES)
    rows = session.execute(
        select(
            Step.sortie_id,
            Step.checkpoint_id,
            func.count(Step.id),
            func.sum(case((reviewed, 1), else_=0)),
            func.sum(case((reviewed & Step.intervened.is_(True), 1), else_=0)),
        )
        .where(Step.sortie_id.in_(recent))
        .group_by(Step.sortie_id, Step.checkpoint_id)
    ).all()
    sorties = {
        s.id: SortieRate(sortie_id=s.id, started_at=s.started_at, ended=s.ended_at is not None)
        for s in session.scalars(select(Sortie).where(Sortie.id.in_(recent)))
    }
    checkpoints: dict[int | None, CheckpointRate] = {}
    for sortie_id, checkpoint_id, steps, n_reviewed, interventions in rows:
        counts = (int(steps), int(n_reviewed), int(interventions))
        sortie = sorties[sortie_id]
        sortie.add(*counts)
        sortie.by_checkpoint.setdefault(checkpoint_id, RateCount()).add(*counts)
        per_ckpt = checkpoints.setdefault(
            checkpoint_id, CheckpointRate(checkpoint_id=checkpoint_id)
        )
        per_ckpt.add(*counts)
        per_ckpt.sorties += 1
    known = [i for i in checkpoints if i is not None]
    methods = {
        row.id: row.method
        for row in session.execute(
            select(Checkpoint.id, Checkpoint.method).where(Checkpoint.id.in_(known))
        )
    }
    for c in checkpoints.values():
        c.method = methods.get(c.checkpoint_id) if c.checkpoint_id is not None else None
    ordered = sorted(
        checkpoints.values(), key=lambda c: (c.checkpoint_id is None, c.checkpoint_id or 0)
    )
    return InterventionRates([sorties[i] for i in sorted(sorties)], ordered)
