"""Request and response bodies of the retraining routes (jobs, promote, roll back, online
mode, intervention rates)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, Field, StringConstraints

from server.api.params import RowId
from server.api.schemas import CheckpointPublic, Strict
from server.online import DEFAULT_EVERY

Reason = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=2000)]


class RetrainCreate(Strict):
    """Start a retrain: ``method`` None runs the product default (SPAR-HA)."""

    sortie_ids: Annotated[list[RowId], Field(min_length=1, max_length=1000)]
    method: Annotated[str, StringConstraints(max_length=32)] | None = None
    hyperparams: dict[str, Any] = Field(default_factory=dict)
    parent_id: RowId | None = None


class JobPublic(BaseModel):
    id: int
    status: str
    method: str
    sortie_ids: list[int]
    config: dict[str, Any]
    base_checkpoint_id: int | None
    result_checkpoint_id: int | None
    progress: float
    detail: dict[str, Any] | None
    error: str | None
    worker: str | None
    attempts: int
    requested_by_id: int | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class PromoteIn(Strict):
    """A reason is needed only to promote past a failed (or missing) validation gate."""

    reason: Reason | None = None


class RollbackIn(Strict):
    """Roll back to ``to`` (any checkpoint that was active before), or to the parent."""

    to: RowId | None = None


class OnlineIn(Strict):
    enabled: bool
    every: Annotated[int, Field(ge=1, le=10_000)] = DEFAULT_EVERY


class OnlinePublic(BaseModel):
    sortie_id: int
    enabled: bool
    every: int | None
    jobs: list[int]


class CheckpointDetail(CheckpointPublic):
    config: dict[str, Any]
    gate_report: dict[str, Any] | None
    lineage: list[int]  # ids, root first, ending with this one
    trained_on: list[int]


class RatePublic(BaseModel):
    """Steps of one checkpoint within a sortie."""

    checkpoint_id: int | None
    steps: int
    reviewed_steps: int
    interventions: int
    rate: float | None  # interventions / reviewed_steps


class SortieRatePublic(BaseModel):
    sortie_id: int
    started_at: datetime | None
    ended: bool
    steps: int
    reviewed_steps: int
    interventions: int
    rate: float | None
    by_checkpoint: list[RatePublic]


class CheckpointRatePublic(BaseModel):
    checkpoint_id: int | None
    method: str | None
    sorties: int
    steps: int
    reviewed_steps: int
    interventions: int
    rate: float | None


class InterventionRatesPublic(BaseModel):
    reviewed_sources: list[str]  # decision sources counted as reviewed
    sorties: list[SortieRatePublic]  # oldest first
    checkpoints: list[CheckpointRatePublic]  # by id; null: steps with no checkpoint
