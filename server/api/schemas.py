"""Request and response bodies (Create / Update / Public, as the FastAPI template splits them)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StringConstraints,
    field_validator,
)

from core.actions import InvalidActionError, validate_action
from core.queries.types import MAX_LABEL_BUDGET, MAX_MIN_GAP
from core.runner import GateMode
from core.sim.presets import PRESETS
from server.api.params import RowId, StepIndex
from storage.users import USERNAME_PATTERN

# A decision's fields are strict (REST and WebSocket alike): "1", 1.0 or true for a
# branch, "3" for a step, "0.5" for a label are refused, never coerced into an action.
Branch = Annotated[StrictInt, Field(ge=0, le=2)]
ActionList = Annotated[list[Branch], Field(min_length=4, max_length=4)]
Username = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=USERNAME_PATTERN)]
Password = Annotated[str, StringConstraints(min_length=8, max_length=256)]
Label = Annotated[StrictFloat, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]  # an int is a float
Seconds = Annotated[StrictFloat, Field(allow_inf_nan=False)]


class Strict(BaseModel):
    """Unknown fields are refused (a typo is an error, not a silent default)."""

    model_config = ConfigDict(extra="forbid")


class LoginIn(Strict):
    username: Annotated[str, StringConstraints(min_length=1, max_length=64)]
    password: Annotated[str, StringConstraints(min_length=1, max_length=256)]


class UserPublic(BaseModel):
    id: int
    username: str
    role: str
    disabled: bool = False
    created_at: datetime | None = None


class LoginOut(BaseModel):
    token: str
    token_type: Literal["bearer"] = "bearer"
    expires_at: datetime
    csrf_token: str
    user: UserPublic


class QueriesIn(Strict):
    """A sortie's query settings (``core.queries.QuerySettings``); a field not given takes
    the admin's default (``GET /api/queries/defaults``). The values are checked by
    ``QuerySettings`` (422 with its reason)."""

    rule: Annotated[str, StringConstraints(min_length=1, max_length=16)] | None = None
    label_budget: Annotated[StrictInt, Field(ge=0, le=MAX_LABEL_BUDGET)] | None = None
    min_gap: Annotated[StrictInt, Field(ge=0, le=MAX_MIN_GAP)] | None = None


class SortieCreate(Strict):
    preset: str = "medium"
    river_seed: Annotated[StrictInt, Field(ge=0, le=2**31 - 1)] = 0
    ic_seed: Annotated[StrictInt, Field(ge=0, le=2**31 - 1)] = 0
    mode: GateMode = GateMode.GATE
    checkpoint_id: RowId | None = None
    veto_window_s: Annotated[Seconds, Field(ge=0.2, le=30)] = 2.0
    decision_timeout_s: Annotated[Seconds, Field(ge=1, le=600)] | None = None
    step_hz: Annotated[Seconds, Field(ge=0.5, le=50)] = 10.0
    queries: QueriesIn | None = None  # None: the admin's defaults

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str) -> str:
        if v not in PRESETS:
            raise ValueError(f"unknown preset {v!r}; choose one of {', '.join(sorted(PRESETS))}")
        return v


class SegmenterParamsIn(Strict):
    """Some fields of ``WaterSegmenterParams`` (the rest keep their values); strict types,
    so ``"90"`` or ``90.5`` for a hue is refused rather than guessed at."""

    hue_min: StrictInt | None = None
    hue_max: StrictInt | None = None
    saturation_min: StrictInt | None = None
    value_min: StrictInt | None = None
    value_max: StrictInt | None = None
    texture_max: StrictInt | StrictFloat | None = None
    texture_window: StrictInt | None = None
    close_size: StrictInt | None = None
    open_size: StrictInt | None = None


class SegmenterParamsOut(BaseModel):
    name: str
    params: dict[str, int | float]
    source: Literal["admin", "environment"]  # admin: set on the admin page (persisted)
    defaults: dict[str, int | float]  # the environment's values (what reset goes back to)
    fields: dict[str, dict[str, Any]]  # per field: min, max, integer, help


class SegmenterUsed(BaseModel):
    name: str
    params: dict[str, int | float] | None


class PoseTelemetry(BaseModel):
    x: float
    y: float
    z: float
    yaw: float


class VehicleStatus(BaseModel):
    """A MAVLink vehicle's telemetry (``core.vehicle.telemetry``) and flight readiness."""

    pose: PoseTelemetry | None
    lat_deg: float | None
    lon_deg: float | None
    abs_alt_m: float | None
    rel_alt_m: float | None
    roll_deg: float | None
    pitch_deg: float | None
    yaw_deg: float | None
    battery_pct: float | None
    battery_v: float | None
    gps_fix: str
    satellites: int
    gps_reported: bool
    flight_mode: str
    armed: bool
    in_air: bool
    heartbeat_age_s: float | None
    link_alive: bool
    airborne: bool
    busy: bool  # a take-off or landing is in progress
    preflight: list[str]  # why a take-off would be refused now (empty: clear)
    min_satellites: int


class SortiePublic(BaseModel):
    id: int
    state: str
    mode: str | None
    vehicle: str | None
    preset: str | None
    river_seed: int | None
    ic_seed: int | None
    # The imported site a real vehicle flies (None: a simulated river, preset/river_seed).
    site: str | None = None
    checkpoint_id: int | None
    controller: str | None
    t: int
    steps: int
    interventions: int
    intervention_rate: float
    episode_reward: float | None
    started_at: datetime
    ended_at: datetime | None
    end_reason: str | None
    stop_reason: str | None
    live: bool
    # The server process that flies it while it is open (several servers on one store).
    owner_server: str | None = None
    # The segmenter the sortie flies with and its parameters (None: ground truth).
    segmenter: SegmenterUsed | None = None
    # Its query settings (rule, label_budget, min_gap; None: flown before queries), and
    # while it flies here its planner's counts (labels_used, label_budget, ...).
    queries: dict[str, Any] | None = None
    labels: dict[str, int] | None = None


class SortieList(BaseModel):
    items: list[SortiePublic]
    total: int
    limit: int
    offset: int


class DecisionIn(Strict):
    t: StepIndex
    action: ActionList | None = None
    label: Label = 0.0

    @field_validator("action")
    @classmethod
    def _valid_action(cls, v: list[int] | None) -> list[int] | None:
        if v is not None:
            try:
                validate_action(v)
            except InvalidActionError as exc:
                raise ValueError(str(exc)) from exc
        return v


class DecisionOut(BaseModel):
    t: int
    executed: list[int]
    intervened: bool


class HandoverIn(Strict):
    username: Username


class PosePublic(BaseModel):
    x: float
    y: float
    z: float
    yaw: float


class EffectiveDecision(BaseModel):
    human_action: list[int] | None
    intervened: bool
    label: float
    excluded: bool
    revision: int


class RevisionPublic(BaseModel):
    revision: int
    author: str | None
    created_at: datetime | None
    reason: str | None
    human_action: list[int] | None
    intervened: bool
    label: float
    excluded: bool


class StepQueryPublic(BaseModel):
    rule: str
    score: float | None
    probability: float | None
    answer: str  # demonstrated | skipped
    latency_ms: float | None


class StepPublic(BaseModel):
    id: int
    t: int
    agent_action: list[int]
    human_action: list[int] | None
    executed_action: list[int]
    intervened: bool
    label: float
    excluded: bool
    branch_probs: list[list[float]] | None
    agent_logp: float
    estimated_reward: float | None
    true_reward: float | None
    checkpoint_id: int | None
    decision_source: str | None
    decided_by: str | None
    decision_latency_ms: float | None
    pose: PosePublic | None
    rgb_frame: str | None
    mask_frame: str | None
    done: bool
    end_reason: str | None
    recorded_at: datetime
    query: StepQueryPublic | None = None  # the step was asked as a query (decided_by answered)
    effective: EffectiveDecision
    history: list[RevisionPublic] | None = None


class StepList(BaseModel):
    items: list[StepPublic]
    total: int
    offset: int
    limit: int


class RelabelIn(Strict):
    intervened: StrictBool
    human_action: ActionList | None = None
    label: Label = 0.0
    excluded: StrictBool = False
    reason: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=2000)]


class CheckpointPublic(BaseModel):
    id: int
    parent_id: int | None
    method: str
    status: str
    sha256: str
    created_at: datetime
    promoted_at: datetime | None
    metrics: dict[str, Any]
    gate_passed: bool | None = None  # the validation gate's verdict; None: not gated


class UserCreate(Strict):
    username: Username
    role: Literal["overseer", "annotator", "admin"]
    password: Password


class UserUpdate(Strict):
    role: Literal["overseer", "annotator", "admin"] | None = None
    disabled: StrictBool | None = None
    password: Password | None = None


class TokenCreate(Strict):
    name: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=64)]


class TokenPublic(BaseModel):
    id: int
    name: str
    created_at: datetime
    revoked_at: datetime | None
    expires_at: datetime
    last_used_at: datetime | None


class TokenIssued(BaseModel):
    id: int
    token: str
    expires_at: datetime


class AuditPublic(BaseModel):
    id: int
    actor: str | None
    action: str
    target: str | None
    detail: dict[str, Any]
    created_at: datetime
