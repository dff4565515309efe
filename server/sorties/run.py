"""One live sortie's state machine: its states and transitions, who controls it, and the
decisions and controls that reach it from the API's threads.

States: ``ready`` (created, not started) -> ``running`` <-> ``holding`` (a step could not
be settled: no overseer, decision timeout) ; ``paused`` and ``estop`` (the vehicle holds;
only an explicit resume continues) ; ``ended`` (the episode ended or it was stopped).
Every hold, e-stop and pause is a failsafe event in the store.

``SortieRun`` is the sortie the API sees. Its loop flies on the thread of a
``server.sorties.driver.SortieDriver``, which it lets fly (``FlightControl``); its viewers
get what ``server.sorties.publisher.SortiePublisher`` sends, which also holds the open
step a reconnecting viewer resumes on.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from core.actions import Action
from core.end_reasons import EndReason
from core.queries import QueryPlanner, QuerySettings
from core.runner import Decision, DecisionGate, Frame, GateMode, StepLoop
from core.runner.gate import HOLD_ESTOP, CountdownStop
from server.sorties.driver import EndSink, EventSink, SortieDriver
from server.sorties.hub import SortieHub
from server.sorties.publisher import FramePayload, SortiePublisher, SortieStats

HOLD_PAUSED = "paused"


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
    queries: QuerySettings = field(default_factory=QuerySettings)  # asked steps (core.queries)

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
            "queries": self.queries.to_dict(),
        }


class SortieRun:
    """A sortie in flight. Thread-safe: the API's threads call in, the loop runs apart
    (the driver's thread, started here: it waits until ``start``)."""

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
        planner: QueryPlanner | None = None,
    ) -> None:
        self.sortie_id = sortie_id
        self.planner = planner  # asks the overseer to demonstrate (None: asks nothing)
        self.spec = spec
        self.loop = loop
        self.gate = gate
        self.hub = hub
        self.stop_reason: str | None = None
        self.end_reason: EndReason | None = None
        self._record_event = record_event
        self._state = SortieState.READY
        self._state_reason: str | None = None
        self._controller = controller
        self._connections: dict[int, int] = {}
        self._cond = threading.Condition()
        self._stop = False
        self._publisher = SortiePublisher(
            hub=hub,
            media=media,
            policy=loop.policy,
            mode=spec.mode,
            auto=gate is None,
            labels=planner.counts if planner is not None else None,
        )
        loop.observers.append(self._publisher)
        if gate is not None:
            gate.on_open = self._publisher.step_opened
            gate.on_stop = self._publisher.countdown_stopped
        self._driver = SortieDriver(
            sortie_id=sortie_id,
            loop=loop,
            first_frame=first_frame,
            pace_hz=spec.step_hz if gate is None else None,  # auto mode flies at its own pace
            control=self,
            publisher=self._publisher,
            record_event=record_event,
            record_end=record_end,
        )
        self._driver.start()

    # --------------------------------------------------------------- reading
    @property
    def state(self) -> SortieState:
        return self._state

    @property
    def state_reason(self) -> str | None:
        return self._state_reason

    @property
    def stats(self) -> SortieStats:
        """The running totals the viewers are shown."""
        return self._publisher.stats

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
            "labels": self.planner.counts() if self.planner is not None else None,
        }

    def resync_messages(self) -> list[dict[str, Any]]:
        """What a (re)connecting viewer needs: the state and the open proposal."""
        messages = [self.state_message()]
        proposal = self._publisher.open_proposal(self.loop.t)
        if proposal is not None:
            messages.append(proposal)
        return messages

    def current_frames(self) -> list[FramePayload]:
        """The open step's frames (kind, t, payload), for a viewer that just connected."""
        return self._publisher.frames_of(self.loop.t)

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
        self._driver.join(wait_s)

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

    # ------------------------------------------- FlightControl, for the driver
    def wait_to_fly(self) -> bool:
        """Block while ready, paused or e-stopped; False once stopped."""
        with self._cond:
            while not self._stop and self._state in (
                SortieState.READY,
                SortieState.PAUSED,
                SortieState.ESTOP,
            ):
                self._cond.wait()
            return not self._stop

    def held(self, reason: str) -> bool:
        """A running sortie holds; False (nothing to report) once stopped."""
        with self._cond:
            if self._stop:
                return False
            if self._state in (SortieState.RUNNING, SortieState.HOLDING):
                self._set_state(SortieState.HOLDING, reason)
            return True

    def settled(self) -> None:
        """A step flew: a holding sortie runs again."""
        with self._cond:
            if self._state == SortieState.HOLDING:
                self._set_state(SortieState.RUNNING)

    def failed(self, note: str) -> None:
        """The loop raised: ``note`` is why the sortie stops."""
        self.stop_reason = note

    def ending(self, end_reason: EndReason | None) -> str | None:
        """Keep the episode's end reason; why the sortie ends (it, else the stop reason)."""
        self.end_reason = end_reason
        return str(end_reason) if end_reason else self.stop_reason

    def ended(self, why: str | None) -> None:
        """The store has closed the sortie (or failed to): ``ended``, saying why."""
        with self._cond:
            self._set_state(SortieState.ENDED, why)
