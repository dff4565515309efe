"""What flows through one step of the loop: frame, proposal, decision, execution."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from core.actions import Action, validate_action
from core.buffer import HitlStep
from core.end_reasons import EndReason
from core.queries.types import QueryResult


@dataclass(frozen=True)
class VehiclePose:
    """Local pose in metres and radians (x east/along, y, z up, yaw)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


class Frame:
    """One camera frame: the image (rendered lazily when the source can), truth if known.

    ``truth_mask`` is the ground-truth (128, 128) water mask of a simulated camera (None
    for real video); ``rgb()`` returns the display image, rendering it once on first use
    so that loops nobody watches never pay for it.
    """

    __slots__ = (
        "_render",
        "_render_at",
        "_rgb",
        "pose",
        "segmentation",
        "t",
        "telemetry",
        "truth_mask",
    )

    def __init__(
        self,
        *,
        t: int,
        truth_mask: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        render: Callable[[], np.ndarray] | None = None,
        render_at: Callable[[int], np.ndarray] | None = None,
        pose: VehiclePose | None = None,
        telemetry: dict[str, Any] | None = None,
    ) -> None:
        if rgb is None and render is None and truth_mask is None:
            raise ValueError("a frame needs an image, a renderer or a truth mask")
        self.t = t
        self.truth_mask = truth_mask
        self._rgb = rgb
        self._render = render
        self._render_at = render_at
        self.pose = pose
        self.telemetry = telemetry or {}
        # The mask the policy saw, set by the loop once it has segmented this frame.
        self.segmentation: np.ndarray | None = None

    @property
    def has_image(self) -> bool:
        """Whether ``rgb()`` can give an image."""
        return self._rgb is not None or self._render is not None

    def rgb_at(self, width: int) -> np.ndarray:
        """The image ``width`` pixels wide (same aspect): rendered at that size when the
        source can (cheaper than rendering big and shrinking), else the image resized."""
        if self._rgb is None and self._render_at is not None:
            return self._render_at(width)
        import cv2

        image = self.rgb()
        h, w = image.shape[:2]
        size = (width, max(1, round(h * width / w)))
        return cv2.resize(image, size, interpolation=cv2.INTER_AREA)

    def rgb(self) -> np.ndarray:
        """The (H, W, 3) uint8 RGB image of this frame."""
        if self._rgb is None:
            if self._render is None:
                raise ValueError("this frame has no image (a truth-mask-only source)")
            self._rgb = self._render()
            self._render = None
        return self._rgb


@dataclass(frozen=True)
class Proposal:
    """The policy's proposal for one step, and which checkpoint made it."""

    action: Action  # a^a
    logp: float  # log pi(a^a | s)
    probs: np.ndarray  # (4, 3) per-branch probabilities
    reward_estimate: float  # R_phi(s, a^a)
    checkpoint_id: int | None  # the store's id of the proposing checkpoint, when known
    # z_t, the GRU output the heads read (latent,), for query rules that look at states.
    features: np.ndarray | None = None


class DecisionOrigin(StrEnum):
    """Who settled a step; the values are the store's ``DecisionSource``."""

    HUMAN = "human"  # an overseer in the console
    SCRIPTED = "scripted"  # the scripted overseer
    TIMEOUT = "timeout"  # a veto window ran out: the proposal executed unopposed
    AUTO = "auto"  # nobody oversees: the proposal executed unreviewed


@dataclass(frozen=True)
class Decision:
    """How a step was settled: approved (``human_action`` None) or overridden."""

    origin: DecisionOrigin
    human_action: Action | None = None
    label: float = 0.0  # evaluative label f_t (COACH)
    decided_by: int | None = None  # the store's user id of the overseer, when a person
    latency_ms: float | None = None  # proposal offered -> decision taken
    reason: str | None = None  # why it was overridden (the scripted overseer says)
    detail: Any = None  # the decider's own record (e.g. an ``OverseerDecision``)
    taken_at: float | None = None  # time.monotonic() when it was taken (a person's click)
    # The step was asked as a query (``core.queries``): answered (``human_action`` is the
    # demonstrated motion, it flew) or skipped (then decided as any other step).
    query: QueryResult | None = None

    def __post_init__(self) -> None:
        if self.human_action is not None:
            object.__setattr__(self, "human_action", validate_action(self.human_action))
        if self.demonstrated and self.human_action is None:
            raise ValueError("an answered query needs the demonstrated motion")

    @property
    def demonstrated(self) -> bool:
        """The overseer was asked and chose the motion (a label, not an intervention)."""
        return self.query is not None and self.query.demonstrated

    @property
    def intervened(self) -> bool:
        """m_t: the overseer replaced the proposal it saw (``human_action`` flew). An answered
        query also flies ``human_action``, but its proposal was hidden: not an override."""
        return self.human_action is not None and not self.demonstrated

    @property
    def overseer_intervened(self) -> bool:
        """An overseer (a person, the scripted one) replaced the proposal. A pilot flying
        in the policy's place (``core.runner.pilots``: origin AUTO, nobody oversees)
        replaces every proposal, and none of those is an intervention."""
        return self.intervened and self.origin is not DecisionOrigin.AUTO

    def executed(self, proposal: Proposal) -> Action:
        """a^e = a^h if the overseer overrode or demonstrated, else a^a."""
        return self.human_action if self.human_action is not None else proposal.action


@dataclass(frozen=True)
class Hold:
    """The step could not be settled (no overseer, timeout, e-stop): the vehicle holds."""

    reason: str


@dataclass(frozen=True)
class Execution:
    """What executing an action did (reward is known only in simulation)."""

    reward: float | None
    terminated: bool
    truncated: bool
    end_reason: EndReason | None
    pose: VehiclePose | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        """The episode ended with this step."""
        return self.terminated or self.truncated


@dataclass
class StepTiming:
    """When each stage of a step happened (``time.monotonic()`` seconds), for latency
    figures: proposal ready, decision taken, record durable, command issued."""

    proposed_at: float
    decided_at: float = float("nan")
    recorded_at: float = float("nan")
    commanded_at: float = float("nan")


@dataclass(frozen=True)
class LoopStep:
    """Everything known about a decided step; handed to the recorder before the command.

    ``outcome`` is the execution as the vehicle predicts it (a simulator knows it exactly)
    or None when only the command itself will tell (a real vehicle); ``hitl`` is the
    buffer record built from it.
    """

    t: int
    frame: Frame
    mask: np.ndarray  # (128, 128) the segmentation the policy saw
    obs: np.ndarray  # (256,) uint8 patch grid
    proposal: Proposal
    decision: Decision
    executed: Action
    outcome: Execution | None
    hitl: HitlStep
    timing: StepTiming = field(default_factory=lambda: StepTiming(float("nan")))


def hitl_step(
    obs: np.ndarray, proposal: Proposal, decision: Decision, outcome: Execution | None
) -> HitlStep:
    """The buffer record of a decided step (outcome unknown: not done, no reward)."""
    done = outcome.done if outcome is not None else False
    end_reason = outcome.end_reason if outcome is not None and done else None
    # The paper drops the terminal transition of a violation nobody prevented.
    excluded = bool(
        end_reason is not None
        and end_reason.is_safety_violation
        and not decision.intervened
        and not decision.demonstrated
    )
    return HitlStep(
        obs=np.asarray(obs, dtype=np.uint8),
        agent_action=proposal.action,
        human_action=decision.human_action,
        executed_action=decision.executed(proposal),
        intervened=decision.intervened,
        demonstrated=decision.demonstrated,
        query_probability=decision.query.ask.probability
        if decision.query is not None and decision.demonstrated
        else 1.0,
        label=decision.label,
        agent_logp=proposal.logp,
        true_reward=float(outcome.reward)
        if outcome is not None and outcome.reward is not None
        else None,
        done=done,
        end_reason=end_reason,
        excluded=excluded,
    )
