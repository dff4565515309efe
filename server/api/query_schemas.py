"""The query API's bodies: the admin's defaults, an overseer's answer, labels per sortie."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, StrictBool, model_validator

from server.api.params import StepIndex
from server.api.schemas import ActionList, QueriesIn, Strict


class QueryDefaultsOut(BaseModel):
    rule: str
    label_budget: int
    min_gap: int
    rules: list[str]  # the rules a sortie may ask with
    source: Literal["admin", "built-in"]  # admin: set with PUT (persisted)


class QueryDefaultsIn(QueriesIn):
    """Some fields of the default settings (the rest keep their values)."""


class AnswerIn(Strict):
    """A query's answer: the motion the overseer would fly, or ``skip`` ("can't tell")."""

    t: StepIndex
    motion: ActionList | None = None
    skip: StrictBool = False

    @model_validator(mode="after")
    def _one_answer(self) -> AnswerIn:
        if (self.motion is None) != self.skip:
            raise ValueError("answer with a motion, or with skip true (can't tell); not both")
        return self


class AnswerOut(BaseModel):
    t: int
    answer: str  # demonstrated | skipped
    motion: list[int] | None
    latency_ms: float | None
    proposed: str | None  # the proposal, shown once answered


class SortieLabelsPublic(BaseModel):
    sortie_id: int
    started_at: datetime | None
    ended: bool
    query_rule: str | None
    label_budget: int | None
    steps: int
    reviewed_steps: int
    labels: int  # interventions + answered queries
    interventions: int
    queries_asked: int
    queries_answered: int
    queries_skipped: int
    approvals: int


class LabelsPublic(BaseModel):
    sorties: list[SortieLabelsPublic]  # oldest first
