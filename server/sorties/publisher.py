"""What a live sortie's viewers are sent, and what a (re)connecting viewer resumes on.

``SortiePublisher`` watches the step loop (a ``LoopObserver``) and the decision gate (its
``on_open`` and ``on_stop`` hooks) and turns them into the WebSocket messages of API.md:
``proposal``, ``countdown_stopped``, ``step``, ``hold`` and ``checkpoint``. It keeps the
open step's ``proposal`` message and frames (an RGB JPEG and the water-mask PNG) so that a
viewer that connects mid-step gets them without waiting for the next step; it also keeps
the running totals the ``step`` message carries (``SortieStats``).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.actions import describe_action, effective_action
from core.runner import Execution, Frame, GateMode, LoopObserver, LoopStep, PolicySlot, Proposal
from core.runner.gate import CountdownStop, OpenStep
from server.sorties.hub import FRAME_MASK_PNG, FRAME_RGB_JPEG, SortieHub
from server.sorties.media import encode_jpeg, encode_mask_png
from server.sorties.queries import query_message

RATE_WINDOW = 50  # steps in the intervention-rate moving average (CONSOLE.md)

FramePayload = tuple[int, int, bytes]  # kind (FRAME_RGB_JPEG, FRAME_MASK_PNG), t, payload


@dataclass
class SortieStats:
    """Running totals shown live on the overseer page."""

    steps: int = 0
    interventions: int = 0
    episode_reward: float = 0.0

    def __post_init__(self) -> None:
        self.window: deque[bool] = deque(maxlen=RATE_WINDOW)

    def add(self, intervened: bool, reward: float | None) -> None:
        self.steps += 1
        self.interventions += int(intervened)
        self.episode_reward += float(reward or 0.0)
        self.window.append(intervened)

    def to_dict(self) -> dict[str, Any]:
        rate = sum(self.window) / len(self.window) if self.window else 0.0
        return {
            "steps": self.steps,
            "interventions": self.interventions,
            "intervention_rate_50": rate,
            "episode_reward": self.episode_reward,
        }


def encode_frames(t: int, frame: Frame) -> list[FramePayload]:
    """Step ``t``'s frame as the viewers get it: the RGB JPEG, then the mask PNG (the
    segmenter's mask, else the simulator's ground truth; none when there is neither)."""
    mask = frame.segmentation if frame.segmentation is not None else frame.truth_mask
    frames = [(FRAME_RGB_JPEG, t, encode_jpeg(frame.rgb()))]
    if mask is not None:
        frames.append((FRAME_MASK_PNG, t, encode_mask_png(mask)))
    return frames


class SortiePublisher(LoopObserver):
    """Pushes the loop's stages to the sortie's viewers and caches the open step for
    newcomers. Thread-safe: the loop's thread, the gate's, the media pool's and the API's
    all call in; the cache's lock is never held while encoding or publishing.

    ``policy`` is the loop's policy slot (its switches say what a proposal flies, after a
    hot-swap too); ``auto``: nobody decides, so a proposal is shown as soon as it is made
    (with a gate it is shown when the gate opens the step, with its countdown).
    """

    def __init__(
        self,
        *,
        hub: SortieHub,
        media: Executor,
        policy: PolicySlot,
        mode: GateMode,
        auto: bool,
        labels: Callable[[], dict[str, int]] | None = None,
    ) -> None:
        self.hub = hub
        self.media = media
        self.policy = policy
        self.mode = mode
        self.auto = auto
        self.stats = SortieStats()
        self.labels = labels  # the sortie's query planner's counts, when it asks
        self._query: dict[str, Any] | None = None  # the open query's message, if one is open
        self._lock = threading.Lock()
        self._proposal: dict[str, Any] | None = None  # the last step's `proposal` message
        self._frame: Frame | None = None  # and its frame, as read
        self._frames: list[FramePayload] = []  # and that frame encoded, once it is

    # --------------------------------------------------------------- the cache
    def open_proposal(self, t: int) -> dict[str, Any] | None:
        """The ``proposal`` message of step ``t``, if that is the step last proposed."""
        with self._lock:
            proposal, query = self._proposal, self._query
        if query is not None and query["t"] == t:
            return query  # the proposal stays hidden while its query is open
        return proposal if proposal is not None and proposal["t"] == t else None

    def frames_of(self, t: int) -> list[FramePayload]:
        """Step ``t``'s frames (kind, t, payload) if it is the step last proposed; encoded
        now when nobody watched as it was proposed."""
        with self._lock:
            proposal, frame, frames = self._proposal, self._frame, self._frames
        if not frames and frame is not None and frame.has_image and proposal is not None:
            frames = encode_frames(proposal["t"], frame)
            self._keep_frames(frame, frames)
        return [f for f in frames if f[1] == t]

    def _keep_frames(self, frame: Frame, frames: list[FramePayload]) -> None:
        """Cache ``frames`` unless a newer step was proposed meanwhile (its own frames
        must not be shadowed by an older step's)."""
        with self._lock:
            if self._frame is frame:
                self._frames = frames

    def _update_proposal(
        self, t: int | None, change: Callable[[dict[str, Any]], dict[str, Any]]
    ) -> dict[str, Any] | None:
        """Replace the cached proposal of step ``t`` by ``change`` of it; the new message,
        or None when the cached one is not step ``t``'s."""
        with self._lock:
            message = self._proposal
            if t is None or message is None or message["t"] != t:
                return None
            self._proposal = change(message)
            return self._proposal

    # ------------------------------------------------------------- the loop
    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        flies = effective_action(proposal.action, self.policy.net.cfg.switches)
        message = {
            "type": "proposal",
            "t": t,
            "action": list(proposal.action),
            # What the vehicle will do if approved: the switches (first branch wins,
            # no backward motion) turn the proposed action into the motion flown.
            "flies": list(flies),
            "describe": describe_action(flies),
            "describe_proposed": describe_action(proposal.action),
            "probs": np.round(proposal.probs, 4).tolist(),
            "logp": proposal.logp,
            "reward_estimate": proposal.reward_estimate,
            "checkpoint_id": proposal.checkpoint_id,
            "mode": str(self.mode),
            "countdown_ms": None,
            "countdown_stopped": False,
            "timeout_ms": None,
        }
        with self._lock:
            self._proposal, self._frame, self._frames = message, frame, []
        if self.auto:
            self.hub.publish_json(message)
        if self.hub.n_viewers and frame.has_image:
            self.media.submit(self._encode_and_publish, t, frame)

    def _encode_and_publish(self, t: int, frame: Frame) -> None:
        """JPEG + mask PNG of step ``t`` (media thread), then offered to the viewers."""
        frames = encode_frames(t, frame)
        self._keep_frames(frame, frames)
        for kind, ft, payload in frames:
            self.hub.publish_frame(kind, ft, payload)

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        with self._lock:
            self._query = None
        self.stats.add(step.decision.intervened, execution.reward)
        pose = execution.pose
        self.hub.publish_json(
            {
                "type": "step",
                "t": step.t,
                "agent_action": list(step.proposal.action),
                "executed": list(step.executed),
                "intervened": step.decision.intervened,
                "decision_source": str(step.decision.origin),
                "reward": execution.reward,
                "pose": None
                if pose is None
                else {"x": pose.x_m, "y": pose.y_m, "z": pose.z_m, "yaw": pose.yaw_rad},
                "done": execution.done,
                "end_reason": str(execution.end_reason) if execution.end_reason else None,
                "stats": self.stats.to_dict(),
                "demonstrated": step.decision.demonstrated,
                "labels": self.labels() if self.labels is not None else None,
            }
        )

    def on_swap(self, t: int, checkpoint_id: int | None) -> None:
        self.hub.publish_json({"type": "checkpoint", "checkpoint_id": checkpoint_id, "t": t})

    def held(self, t: int, reason: str) -> None:
        """Step ``t`` holds (told once per step and reason, by the sortie's driver)."""
        self.hub.publish_json({"type": "hold", "t": t, "reason": reason})

    # ------------------------------------------------------------- the gate
    def step_opened(self, open_step: OpenStep) -> None:
        """The gate takes decisions for this step from now on: show its proposal, or for
        a query the motions to choose from and not the proposal."""
        if open_step.is_query:
            query = query_message(open_step, self.labels() if self.labels is not None else None)
            with self._lock:
                self._query = query
            self.hub.publish_json(query)
            return
        with self._lock:
            self._query = None
        countdown = open_step.countdown_ends_at

        def with_timers(message: dict[str, Any]) -> dict[str, Any]:
            return {
                **message,
                "countdown_ms": None
                if countdown is None
                else round((countdown - open_step.offered_at) * 1e3),
                "countdown_stopped": open_step.countdown_stopped,
                "timeout_ms": round((open_step.decision_deadline - open_step.offered_at) * 1e3),
            }

        message = self._update_proposal(open_step.t, with_timers)
        if message is not None:
            self.hub.publish_json(message)

    def countdown_stopped(self, stop: CountdownStop) -> None:
        """A countdown stop took effect (told under the gate's lock, so it reaches the
        viewers after the proposal of the step it stopped): which step now waits, and its
        proposal, so the overseer sees what they are deciding."""
        # Cached stopped too: a reconnecting page sees it stopped.
        proposal = self._update_proposal(
            stop.step.t if stop.step is not None else None,
            lambda message: {**message, "countdown_ms": None, "countdown_stopped": True},
        )
        self.hub.publish_json(
            {"type": "countdown_stopped", "t": stop.t, "seen_t": stop.seen_t, "proposal": proposal}
        )
