"""One live sortie: its step loop on a thread of its own, its state, control and viewers.

States: ``ready`` (created, not started) -> ``running`` <-> ``holding`` (a step could not
be settled: no overseer, decision timeout) ; ``paused`` and ``estop`` (the vehicle holds;
only an explicit resume continues) ; ``ended`` (the episode ended or it was stopped).
Every hold, e-stop and pause is a failsafe event in the store.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from core.actions import Action, describe_action, effective_action
from core.end_reasons import EndReason
from core.perception.patchify import patchify_mask
from core.runner import (
    Decision,
    DecisionGate,
    Execution,
    Frame,
    GateMode,
    Held,
    LoopObserver,
    LoopStep,
    Proposal,
    StepLoop,
)
from core.runner.gate import HOLD_ESTOP, CountdownStop, OpenStep
from server.sorties.hub import FRAME_MASK_PNG, FRAME_RGB_JPEG, SortieHub
from server.sorties.media import encode_jpeg, encode_mask_png

log = logging.getLogger(__name__)

HOLD_PAUSED = "paused"
RATE_WINDOW = 50  # steps in the intervention-rate moving average (CONSOLE.md)


class SortieState(StrEnum):
    READY = "ready"
    RUNNING = "running"
    HOLDING = "holding"
    PAUSED = "paused"
    ESTOP = "estop"
    ENDED = "ended"


class SortieStateError(Exception):
    """A transition the sortie's state does not allow (start an ended sortie...)."""


class NotInControlError(Exception):
    """A decision or control change by someone who does not control the sortie."""


@dataclass(frozen=True)
class SortieSpec:
    """What to fly and how it is decided."""

    preset: str
    river_seed: int
    ic_seed: int
    mode: GateMode
    veto_window_s: float
    decision_timeout_s: float
    step_hz: float
    vehicle: str = "sim"

    def to_config(self) -> dict[str, Any]:
        """The sortie row's ``config`` (JSON)."""
        return {
            "preset": self.preset,
            "river_seed": self.river_seed,
            "ic_seed": self.ic_seed,
            "mode": str(self.mode),
            "veto_window_s": self.veto_window_s,
            "decision_timeout_s": self.decision_timeout_s,
            "step_hz": self.step_hz,
            "vehicle": self.vehicle,
        }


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


EventSink = Callable[[str, int | None, dict[str, Any]], None]  # kind, t, detail
EndSink = Callable[[EndReason | None, np.ndarray | None, str | None], None]


class SortieRun:
    """A sortie in flight. Thread-safe: the API's threads call in, the loop runs apart."""

    def __init__(
        self,
        *,
        sortie_id: int,
        spec: SortieSpec,
        loop: StepLoop,
        first_frame: Frame | None,
        gate: DecisionGate | None,
        hub: SortieHub,
        controller: tuple[int, str] | None,
        record_event: EventSink,
        record_end: EndSink,
        media: Executor,
    ) -> None:
        self.sortie_id = sortie_id
        self.spec = spec
        self.loop = loop
        self.gate = gate
        self.hub = hub
        self.media = media
        self.stats = SortieStats()
        self.stop_reason: str | None = None
        self.end_reason: EndReason | None = None
        self._first_frame = first_frame
        self._record_event = record_event
        self._record_end = record_end
        self._state = SortieState.READY
        self._state_reason: str | None = None
        self._controller = controller
        self._connections: dict[int, int] = {}
        self._cond = threading.Condition()
        self._stop = False
        self._last_hold: tuple[int, str] | None = None
        self._last_proposal: dict[str, Any] | None = None
        self._last_frames: list[tuple[int, int, bytes]] = []
        self._last_frame: Frame | None = None
        self._thread = threading.Thread(target=self._run, name=f"sortie-{sortie_id}", daemon=True)
        self._publisher = _Publisher(self)
        loop.observers.append(self._publisher)
        if gate is not None:
            gate.on_open = self._publisher.step_opened
            gate.on_stop = self._publisher.countdown_stopped
        self._thread.start()

    # --------------------------------------------------------------- reading
    @property
    def state(self) -> SortieState:
        return self._state

    @property
    def state_reason(self) -> str | None:
        return self._state_reason

    @property
    def controller(self) -> tuple[int, str] | None:
        """(user id, username) of the overseer in control, if any."""
        return self._controller

    @property
    def live(self) -> bool:
        """Still flying or able to fly."""
        return self._state != SortieState.ENDED

    def state_message(self) -> dict[str, Any]:
        """The ``state`` WebSocket message."""
        return {
            "type": "state",
            "state": str(self._state),
            "reason": self._state_reason,
            "controller": self._controller[1] if self._controller else None,
            "mode": str(self.spec.mode),
            "t": self.loop.t,
            "checkpoint_id": self.loop.policy.checkpoint_id,
        }

    def resync_messages(self) -> list[dict[str, Any]]:
        """What a (re)connecting viewer needs: the state and the open proposal."""
        messages = [self.state_message()]
        if self._last_proposal is not None and self._last_proposal["t"] == self.loop.t:
            messages.append(self._last_proposal)
        return messages

    def current_frames(self) -> list[tuple[int, int, bytes]]:
        """The open step's frames (kind, t, payload), for a viewer that just connected."""
        frame = self._last_frame
        if not self._last_frames and frame is not None and frame.has_image:
            # Nobody watched when it was proposed: encode it now for the newcomer.
            t = self._last_proposal["t"] if self._last_proposal else self.loop.t
            mask = frame.segmentation if frame.segmentation is not None else frame.truth_mask
            self._last_frames = [(FRAME_RGB_JPEG, t, encode_jpeg(frame.rgb()))]
            if mask is not None:
                self._last_frames.append((FRAME_MASK_PNG, t, encode_mask_png(mask)))
        return [f for f in self._last_frames if f[1] == self.loop.t]

    # ----------------------------------------------------------- transitions
    def start(self) -> None:
        with self._cond:
            if self._state != SortieState.READY:
                raise SortieStateError(f"sortie {self.sortie_id} is {self._state}, not ready")
            self._set_state(SortieState.RUNNING)

    def pause(self, actor: str | None = None) -> None:
        with self._cond:
            if self._state not in (SortieState.RUNNING, SortieState.HOLDING):
                raise SortieStateError(f"sortie {self.sortie_id} is {self._state}: cannot pause")
            self._suspend(SortieState.PAUSED, HOLD_PAUSED)
        self._record_event("pause", self.loop.t, {"by": actor})

    def estop(self, actor: str | None = None, actor_id: int | None = None) -> None:
        """Hold the vehicle at once and pause; only ``resume`` continues (audited)."""
        with self._cond:
            if self._state == SortieState.ENDED:
                raise SortieStateError(f"sortie {self.sortie_id} has ended")
            self._suspend(SortieState.ESTOP, HOLD_ESTOP)
        self.loop.vehicle.hold(HOLD_ESTOP)
        self._record_event("estop", self.loop.t, {"by": actor, "by_id": actor_id})

    def resume(self, actor: str | None = None) -> None:
        with self._cond:
            if self._state not in (SortieState.PAUSED, SortieState.ESTOP):
                raise SortieStateError(f"sortie {self.sortie_id} is {self._state}: not paused")
            was = self._state
            if self.gate is not None:
                self.gate.resume()
            self._set_state(SortieState.RUNNING)
        self._record_event("resume", self.loop.t, {"by": actor, "from": str(was)})

    def stop(self, reason: str, *, wait_s: float = 10.0) -> None:
        """End the sortie: the step in progress finishes (recorded and executed), no new
        one starts, and the store closes the sortie with ``reason``."""
        with self._cond:
            if self._state == SortieState.ENDED:
                raise SortieStateError(f"sortie {self.sortie_id} has already ended")
            self._stop = True
            self.stop_reason = reason
            if self.gate is not None:
                self.gate.close()
            self._cond.notify_all()
        self._thread.join(wait_s)

    # --------------------------------------------------------------- control
    def take_control(self, user_id: int, username: str) -> None:
        with self._cond:
            if self._controller is not None and self._controller[0] != user_id:
                raise NotInControlError(
                    f"{self._controller[1]} controls sortie {self.sortie_id}; ask for a handover"
                )
            self._set_controller((user_id, username))

    def release_control(self, user_id: int) -> None:
        with self._cond:
            self._require_controller(user_id)
            self._set_controller(None)

    def hand_over(self, user_id: int, to: tuple[int, str]) -> None:
        with self._cond:
            self._require_controller(user_id)
            self._set_controller(to)

    def viewer_joined(self, user_id: int) -> None:
        with self._cond:
            self._connections[user_id] = self._connections.get(user_id, 0) + 1
            self._update_presence()

    def viewer_left(self, user_id: int) -> None:
        with self._cond:
            n = self._connections.get(user_id, 0) - 1
            if n > 0:
                self._connections[user_id] = n
            else:
                self._connections.pop(user_id, None)
            self._update_presence()

    def is_controller(self, user_id: int) -> bool:
        return self._controller is not None and self._controller[0] == user_id

    def decide(
        self,
        user_id: int,
        t: int,
        action: Sequence[int] | None,
        label: float = 0.0,
        *,
        received_at: float | None = None,
    ) -> tuple[Decision, Action]:
        """Approve (``action`` None) or override step ``t`` as the controlling overseer;
        the winning decision and the action it executes. ``received_at``: when the
        decision reached the server (``time.monotonic()``)."""
        if self.gate is None:
            raise SortieStateError(
                f"sortie {self.sortie_id} is in {self.spec.mode} mode:"
                " the scripted overseer decides"
            )
        if not self.is_controller(user_id):
            raise NotInControlError("you do not control this sortie (take control first)")
        # Read before submitting: once the decision wins, the loop may move on at once.
        proposal = self.loop.pending_proposal
        decision = self.gate.submit(
            t, human_action=action, label=label, user_id=user_id, received_at=received_at
        )
        assert proposal is not None  # an open step always has its proposal pending
        return decision, decision.executed(proposal)

    def stop_countdown(self, user_id: int, seen_t: int | None) -> CountdownStop:
        """Veto mode: stop the countdown of the step open now (``seen_t``: the step the
        overseer's page showed, which may be behind), or make the next step wait; the
        viewers get a ``countdown_stopped`` message. Never refused for being late."""
        if self.gate is None:
            raise SortieStateError("no countdown in auto mode")
        if not self.is_controller(user_id):
            raise NotInControlError("you do not control this sortie")
        return self.gate.stop_countdown(seen_t)

    # ------------------------------------------------------------- internals
    def _require_controller(self, user_id: int) -> None:
        if not self.is_controller(user_id):
            raise NotInControlError("you do not control this sortie")

    def _set_controller(self, who: tuple[int, str] | None) -> None:
        self._controller = who
        self._update_presence()
        self.hub.publish_json(self.state_message())

    def _update_presence(self) -> None:
        if self.gate is not None:
            n = self._connections.get(self._controller[0], 0) if self._controller else 0
            self.gate.set_presence(n)

    def _suspend(self, state: SortieState, reason: str) -> None:
        if self.gate is not None:
            self.gate.suspend(reason)
        self._set_state(state, reason)

    def _set_state(self, state: SortieState, reason: str | None = None) -> None:
        self._state, self._state_reason = state, reason
        self._cond.notify_all()
        self.hub.publish_json(self.state_message())

    def _run(self) -> None:
        end_reason: EndReason | None = None
        try:
            # No first frame (a MAVLink vehicle on the ground): read it once started.
            started = self._first_frame is not None
            if started:
                self.loop.start(self._first_frame)
            period = 1.0 / self.spec.step_hz
            next_at = time.monotonic()
            while True:
                with self._cond:
                    while not self._stop and self._state in (
                        SortieState.READY,
                        SortieState.PAUSED,
                        SortieState.ESTOP,
                    ):
                        self._cond.wait()
                    if self._stop:
                        break
                if not started:
                    self.loop.start()
                    started = True
                if self.gate is None:  # auto mode flies at its own pace
                    delay = next_at - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    next_at = max(next_at + period, time.monotonic() - period)
                result = self.loop.step()
                if isinstance(result, Held):
                    self._on_hold(result)
                    continue
                self._last_hold = None
                with self._cond:
                    if self._state == SortieState.HOLDING:
                        self._set_state(SortieState.RUNNING)
                if self.loop.done:
                    end_reason = result.execution.end_reason
                    break
        except Exception as exc:  # the loop must never die silently: end with the reason
            log.exception("sortie %s stopped on an error", self.sortie_id)
            self.stop_reason = f"error: {type(exc).__name__}: {exc}"
        self._finish(end_reason)

    def _on_hold(self, held: Held) -> None:
        with self._cond:
            if self._stop:
                return
            if self._state in (SortieState.RUNNING, SortieState.HOLDING):
                self._set_state(SortieState.HOLDING, held.reason)
        key = (held.t, held.reason)
        if key != self._last_hold:
            self._last_hold = key
            self._record_event("hold", held.t, {"reason": held.reason})
            self.hub.publish_json({"type": "hold", "t": held.t, "reason": held.reason})

    def _finish(self, end_reason: EndReason | None) -> None:
        final_obs = None
        if end_reason is not None:
            try:
                mask = self.loop.segmenter.segment(self.loop.frames.read())
                final_obs = patchify_mask(np.asarray(mask)).reshape(-1).astype(np.uint8)
            except Exception:  # the final observation is a nicety; the end is not
                log.exception("sortie %s: no final observation", self.sortie_id)
        self.end_reason = end_reason
        # Observers first (frame files flushed, the map told), then the store closes it.
        for observer in self.loop.observers:
            try:
                observer.on_end(str(end_reason) if end_reason else self.stop_reason)
            except Exception:  # an observer's failure must not keep the sortie open
                log.exception("sortie %s: observer failed at the end", self.sortie_id)
        try:
            self._record_end(end_reason, final_obs, self.stop_reason)
        finally:
            with self._cond:
                self._set_state(
                    SortieState.ENDED, str(end_reason) if end_reason else self.stop_reason
                )


class _Publisher(LoopObserver):
    """Pushes the loop's stages to the sortie's viewers."""

    def __init__(self, run: SortieRun) -> None:
        self.run = run

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        run = self.run
        flies = effective_action(proposal.action, run.loop.policy.net.cfg.switches)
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
            "mode": str(run.spec.mode),
            "countdown_ms": None,
            "countdown_stopped": False,
            "timeout_ms": None,
        }
        run._last_proposal = message
        run._last_frames = []
        run._last_frame = frame
        if run.gate is None:  # auto mode: nobody decides, show it at once
            run.hub.publish_json(message)
        if run.hub.n_viewers and frame.has_image:
            run.media.submit(self._encode_and_publish, t, frame)

    def _encode_and_publish(self, t: int, frame: Frame) -> None:
        """JPEG + mask PNG of step ``t`` (media thread), then offered to the viewers."""
        run = self.run
        mask = frame.segmentation if frame.segmentation is not None else frame.truth_mask
        frames = [(FRAME_RGB_JPEG, t, encode_jpeg(frame.rgb()))]
        if mask is not None:
            frames.append((FRAME_MASK_PNG, t, encode_mask_png(mask)))
        run._last_frames = frames
        for kind, ft, payload in frames:
            run.hub.publish_frame(kind, ft, payload)

    def step_opened(self, open_step: OpenStep) -> None:
        """The gate takes decisions for this step from now on: show its proposal."""
        run = self.run
        message = run._last_proposal
        if message is None or message["t"] != open_step.t:
            return
        countdown = open_step.countdown_ends_at
        message = {
            **message,
            "countdown_ms": None
            if countdown is None
            else round((countdown - open_step.offered_at) * 1e3),
            "countdown_stopped": open_step.countdown_stopped,
            "timeout_ms": round((open_step.decision_deadline - open_step.offered_at) * 1e3),
        }
        run._last_proposal = message
        run.hub.publish_json(message)

    def countdown_stopped(self, stop: CountdownStop) -> None:
        """A countdown stop took effect (told under the gate's lock, so it reaches the
        viewers after the proposal of the step it stopped): which step now waits, and its
        proposal, so the overseer sees what they are deciding."""
        run = self.run
        proposal = None
        message = run._last_proposal
        if stop.step is not None and message is not None and message["t"] == stop.step.t:
            proposal = {**message, "countdown_ms": None, "countdown_stopped": True}
            run._last_proposal = proposal  # a reconnecting page sees it stopped too
        run.hub.publish_json(
            {"type": "countdown_stopped", "t": stop.t, "seen_t": stop.seen_t, "proposal": proposal}
        )

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        run = self.run
        run.stats.add(step.decision.intervened, execution.reward)
        pose = execution.pose
        run.hub.publish_json(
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
                "stats": run.stats.to_dict(),
            }
        )

    def on_swap(self, t: int, checkpoint_id: int | None) -> None:
        self.run.hub.publish_json({"type": "checkpoint", "checkpoint_id": checkpoint_id, "t": t})
