"""The sortie's state machine: transitions and their events, who may decide, what a
reconnecting viewer resumes on, and the end (episode or stop) as the store is told it."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from core.end_reasons import EndReason
from core.model import RiverNet
from core.runner import DecisionGate, GateMode, GroundTruthSegmenter, PolicySlot, StepLoop
from core.runner.gate import HOLD_ESTOP, HOLD_NO_OVERSEER
from server.sorties.hub import FRAME_MASK_PNG, FRAME_RGB_JPEG
from server.sorties.run import (
    NotInControlError,
    SortieRun,
    SortieSpec,
    SortieState,
    SortieStateError,
)
from tests.polling import wait_for
from tests.server.sorties.fakes import Answers, HeldExecutor, RecordingHub, Track

pytestmark = pytest.mark.timeout(60)

OLGA, IVAN = (1, "olga"), (2, "ivan")
OVERRIDE = (1, 1, 1, 0)  # lateral left


@dataclass
class Sortie:
    run: SortieRun
    track: Track
    hub: RecordingHub
    events: list[tuple[str, int | None, dict[str, Any]]] = field(default_factory=list)
    ends: list[tuple[EndReason | None, np.ndarray | None, str | None]] = field(default_factory=list)

    def states(self) -> list[tuple[str, str | None]]:
        """The states the viewers were told, in order (with their reasons)."""
        return [(m["state"], m["reason"]) for m in self.hub.of_type("state")]

    def opened(self, t: int) -> dict[str, Any]:
        """Wait for step ``t``'s proposal as the gate opened it (with its timers)."""

        def shown() -> dict[str, Any] | None:
            shown = [m for m in self.hub.of_type("proposal") if m["t"] == t]
            return shown[-1] if shown else None

        message: dict[str, Any] = wait_for(shown, what=f"step {t} to open")
        return message


@contextmanager
def sortie(mode: GateMode = GateMode.GATE, steps: int = 50) -> Iterator[Sortie]:
    """A sortie of ``steps`` steps controlled by olga (not yet connected), stopped after."""
    track, hub = Track(steps), RecordingHub()
    gate = None if mode == GateMode.AUTO else DecisionGate(mode, decision_timeout_s=10.0)
    spec = SortieSpec("easy", 1, 0, mode, veto_window_s=2.0, decision_timeout_s=10.0, step_hz=50)
    loop = StepLoop(
        frames=track,
        segmenter=GroundTruthSegmenter(),
        policy=PolicySlot(RiverNet(), 9),
        decider=gate if gate is not None else Answers(),
        vehicle=track,
    )
    flown: Sortie

    def record_end(reason: EndReason | None, obs: np.ndarray | None, note: str | None) -> None:
        flown.ends.append((reason, obs, note))

    run = SortieRun(
        sortie_id=5,
        spec=spec,
        loop=loop,
        first_frame=track.read(),
        gate=gate,
        hub=hub,
        controller=OLGA,
        record_event=lambda kind, t, detail: flown.events.append((kind, t, detail)),
        record_end=record_end,
        media=HeldExecutor(),
    )
    flown = Sortie(run, track, hub)
    try:
        yield flown
    finally:
        if run.live:
            run.stop("test over")


def test_a_sortie_flies_once_started_and_ends_with_its_episode():
    with sortie(GateMode.AUTO, steps=3) as s:
        assert s.run.state == SortieState.READY and s.track.executed == []
        s.run.start()
        wait_for(lambda: not s.run.live, what="the episode to end")
        assert s.run.end_reason == EndReason.SUCCESS and s.run.stats.steps == 3
        assert s.states() == [("running", None), ("ended", "Success")]
        [(reason, obs, note)] = s.ends
        assert reason == EndReason.SUCCESS and obs is not None and note is None
        with pytest.raises(SortieStateError):
            s.run.start()
        with pytest.raises(SortieStateError):
            s.run.stop("too late")


def test_auto_mode_takes_no_decision_and_no_countdown_stop():
    with sortie(GateMode.AUTO) as s:
        with pytest.raises(SortieStateError, match="scripted overseer decides"):
            s.run.decide(OLGA[0], 0, None)
        with pytest.raises(SortieStateError):
            s.run.stop_countdown(OLGA[0], None)


def test_nobody_connected_holds_once_and_a_decision_flies_it_again():
    with sortie() as s:
        s.run.start()
        wait_for(lambda: s.run.state == SortieState.HOLDING, what="the hold")
        assert s.run.state_reason == HOLD_NO_OVERSEER
        s.run.viewer_joined(OLGA[0])
        s.opened(0)
        decision, executed = s.run.decide(OLGA[0], 0, OVERRIDE)
        assert decision.intervened and executed == OVERRIDE
        wait_for(lambda: s.run.state == SortieState.RUNNING, what="running again")
        assert s.events == [("hold", 0, {"reason": HOLD_NO_OVERSEER})]
        assert s.track.executed[0] == OVERRIDE


def test_only_the_controller_decides_and_control_is_handed_over():
    with sortie() as s:
        s.run.viewer_joined(OLGA[0])
        s.run.start()
        s.opened(0)
        with pytest.raises(NotInControlError):
            s.run.decide(IVAN[0], 0, None)
        with pytest.raises(NotInControlError, match="olga controls"):
            s.run.take_control(*IVAN)
        s.run.hand_over(OLGA[0], IVAN)
        assert s.run.controller == IVAN and s.hub.of_type("state")[-1]["controller"] == "ivan"
        with pytest.raises(NotInControlError):
            s.run.decide(OLGA[0], 0, None)
        s.run.release_control(IVAN[0])
        s.run.take_control(*OLGA)
        assert s.run.is_controller(OLGA[0])


def test_a_reconnecting_viewer_gets_the_state_the_open_proposal_and_its_frames():
    with sortie() as s:
        s.run.viewer_joined(OLGA[0])
        s.run.start()
        proposal = s.opened(0)
        state, again = s.run.resync_messages()
        assert state == s.run.state_message() and state["t"] == 0
        assert again == proposal and again["timeout_ms"] == 10_000
        frames = s.run.current_frames()
        assert [(kind, t) for kind, t, _ in frames] == [(FRAME_RGB_JPEG, 0), (FRAME_MASK_PNG, 0)]
        s.run.decide(OLGA[0], 0, None)
        wait_for(lambda: s.run.loop.t == 1, what="step 0 to fly")
        s.opened(1)
        assert s.run.resync_messages()[1]["t"] == 1  # never the step that flew


def test_pause_estop_and_resume_are_events_and_only_resume_continues():
    with sortie() as s:
        s.run.viewer_joined(OLGA[0])
        s.run.start()
        s.opened(0)
        s.run.pause("olga")
        assert s.run.state == SortieState.PAUSED
        with pytest.raises(SortieStateError):
            s.run.pause("olga")
        s.run.resume("olga")
        s.run.estop("olga", OLGA[0])
        assert s.run.state == SortieState.ESTOP and s.track.holds[-1] == HOLD_ESTOP
        with pytest.raises(SortieStateError):
            s.run.start()
        s.run.resume("olga")
        assert s.run.state == SortieState.RUNNING
        decided = [e for e in s.events if e[0] != "hold"]
        assert decided == [
            ("pause", 0, {"by": "olga"}),
            ("resume", 0, {"by": "olga", "from": "paused"}),
            ("estop", 0, {"by": "olga", "by_id": OLGA[0]}),
            ("resume", 0, {"by": "olga", "from": "estop"}),
        ]
        assert s.track.executed == []  # nothing flew while suspended


def test_a_stopped_sortie_ends_with_its_reason_and_nothing_more_flies():
    with sortie() as s:
        s.run.viewer_joined(OLGA[0])
        s.run.start()
        s.opened(0)
        s.run.stop("stopped by olga")
        assert not s.run.live and s.run.state_reason == "stopped by olga"
        assert s.ends == [(None, None, "stopped by olga")] and s.run.end_reason is None
        assert s.track.executed == [] and s.states()[-1] == ("ended", "stopped by olga")
