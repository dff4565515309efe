"""Labels per sortie from the stored steps: interventions, answered queries, skips, approvals.

A label is an intervention or an answered query (``core.queries``); the label budget of a
sortie counts both. Approvals are the reviewed steps (a person or the scripted overseer
decided them) that flew the proposal: neither an override nor a demonstration. A skipped
query is no label; its step was then approved or overridden and counts as that too. The
flags are as recorded in flight, like ``storage.intervention_stats``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import ColumnElement, case, func, select
from sqlalchemy.orm import Session

from storage.intervention_stats import REVIEWED_SOURCES
from storage.models import Sortie, Step


@dataclass(frozen=True)
class SortieLabels:
    """One sortie's steps and labels by kind."""

    sortie_id: int
    started_at: datetime | None
    ended: bool
    query_rule: str | None  # the sortie's rule (its config), None: asked nothing
    label_budget: int | None
    steps: int
    reviewed_steps: int
    interventions: int
    queries_asked: int
    queries_answered: int
    queries_skipped: int
    approvals: int

    @property
    def labels(self) -> int:
        """Interventions + answered queries (what the label budget counts)."""
        return self.interventions + self.queries_answered


def sortie_labels(session: Session, *, last_sorties: int = 50) -> list[SortieLabels]:
    """The labels of the ``last_sorties`` most recent sorties with steps, oldest first."""
    if last_sorties < 1:
        raise ValueError(f"last_sorties must be >= 1, got {last_sorties}")
    with_steps = select(Step.sortie_id).distinct().subquery()
    recent = select(Sortie.id).where(Sortie.id.in_(select(with_steps.c.sortie_id)))
    ids = list(session.scalars(recent.order_by(Sortie.id.desc()).limit(last_sorties)))
    if not ids:
        return []
    reviewed = Step.decision_source.in_(REVIEWED_SOURCES)
    answered = Step.query_answer == "demonstrated"
    # NULL-safe: a step never asked has no answer, and NOT (NULL = x) is NULL, not true.
    not_answered = Step.query_answer.is_(None) | (Step.query_answer != "demonstrated")

    def count(condition: ColumnElement[bool]) -> ColumnElement[Any]:
        return func.sum(case((condition, 1), else_=0))

    rows = {
        row[0]: row[1:]
        for row in session.execute(
            select(
                Step.sortie_id,
                func.count(Step.id),
                count(reviewed),
                count(reviewed & Step.intervened.is_(True)),
                count(Step.query_rule.is_not(None)),
                count(answered),
                count(Step.query_answer == "skipped"),
                count(reviewed & Step.intervened.is_(False) & not_answered),
            )
            .where(Step.sortie_id.in_(ids))
            .group_by(Step.sortie_id)
        )
    }
    out = []
    for sortie in session.scalars(select(Sortie).where(Sortie.id.in_(ids)).order_by(Sortie.id)):
        queries = (sortie.config or {}).get("queries") or {}
        rule = queries.get("rule")
        numbers = [int(v or 0) for v in rows[sortie.id]]
        out.append(
            SortieLabels(
                sortie.id,
                sortie.started_at,
                sortie.ended_at is not None,
                rule if rule and rule != "off" else None,
                queries.get("label_budget") if rule and rule != "off" else None,
                *numbers,
            )
        )
    return out
