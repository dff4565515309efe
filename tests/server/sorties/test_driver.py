"""The driver: the thread that flies a sortie's loop while its state machine lets it,
reports each hold once, and ends the sortie (observers, then the store, then the state)
whether the episode ended, the sortie was stopped or the loop raised."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from core.end_reasons import EndReason
from core.model import RiverNet
from core.perception.patchify import patchify_mask
from core.runner import (
    Decision,
    DecisionOrigin,
    GateMode,
    GroundTruthSegmenter,
    Hold,
    LoopObserver,
    PolicySlot,
    StepLoop,
)
from core.runner.interfaces import DecisionRequest
from server.sorties.driver import SortieDriver
from server.sorties.publisher import SortiePublisher
from tests.polling import wait_for
from tests.server.sorties.fakes import Answers, HeldExecutor, RecordingHub, Track

pytestmark = pytest.mark.timeout(60)


class StoppedWhileDeciding:
    """A decider whose answer comes with a stop: the sortie is stopped meanwhile, and the
    gate, closed by the stop, answers with a hold."""

    def __init__(self, control: Control) -> None:
        self.control = control

    def decide(self, request: DecisionRequest) -> Hold:
        self.control.stop("stopped by olga")
        return Hold("closed")


class Control:
    """The state machine's side of the driver (``FlightControl``), keeping what it is told
    in ``told`` (shared with the store and the observers, to check the order)."""

    def __init__(self, told: list[tuple[str, Any]]) -> None:
        self.told = told
        self.stop_reason: str | None = None
        self.stopping = False
        self.may_fly = threading.Event()
        self.waiting = threading.Event()  # the driver asked to fly at least once
        self.over = threading.Event()

    def wait_to_fly(self) -> bool:
        self.waiting.set()
        self.may_fly.wait()
        return not self.stopping

    def stop(self, reason: str) -> None:
        self.stop_reason, self.stopping = reason, True
        self.may_fly.set()

    def held(self, reason: str) -> bool:
        self.told.append(("held", reason))
        return not self.stopping

    def settled(self) -> None:
        self.told.append(("settled", None))

    def failed(self, note: str) -> None:
        self.told.append(("failed", note))
        self.stop_reason = note

    def ending(self, end_reason: EndReason | None) -> str | None:
        self.told.append(("ending", end_reason))
        return str(end_reason) if end_reason else self.stop_reason

    def ended(self, why: str | None) -> None:
        self.told.append(("ended", why))
        self.over.set()


class EndWatcher(LoopObserver):
    def __init__(self, told: list[tuple[str, Any]]) -> None:
        self.told = told

    def on_end(self, reason: str | None) -> None:
        self.told.append(("on_end", reason))


class Flight:
    """A driver over ``track`` and ``decider``, with everything it reports kept."""

    def __init__(
        self,
        track: Track,
        decider: Answers | None = None,
        *,
        first_frame: bool = True,
        pace_hz: float | None = None,
        stop_on_hold: bool = False,
    ) -> None:
        self.track = track
        self.told: list[tuple[str, Any]] = []
        self.events: list[tuple[str, int | None, dict[str, Any]]] = []
        self.ends: list[tuple[EndReason | None, np.ndarray | None, str | None]] = []
        self.control = Control(self.told)
        self.hub = RecordingHub()
        publisher = SortiePublisher(
            hub=self.hub,
            media=HeldExecutor(),
            policy=PolicySlot(RiverNet()),
            mode=GateMode.GATE,
            auto=False,
        )
        self.loop = StepLoop(
            frames=track,
            segmenter=GroundTruthSegmenter(),
            policy=publisher.policy,
            decider=decider if decider is not None else StoppedWhileDeciding(self.control),
            vehicle=track,
            observers=[EndWatcher(self.told), publisher],
        )
        self.driver = SortieDriver(
            sortie_id=3,
            loop=self.loop,
            first_frame=track.read() if first_frame else None,
            pace_hz=pace_hz,
            control=self.control,
            publisher=publisher,
            record_event=lambda kind, t, detail: self.events.append((kind, t, detail)),
            record_end=self._record_end,
        )

    def _record_end(
        self, reason: EndReason | None, final_obs: np.ndarray | None, note: str | None
    ) -> None:
        self.told.append(("record_end", reason))
        self.ends.append((reason, final_obs, note))

    def fly_to_the_end(self) -> None:
        self.driver.start()
        self.control.may_fly.set()
        wait_for(self.control.over.is_set, what="the sortie to end")
        self.driver.join(5.0)


def test_the_episode_ends_observers_first_then_the_store_then_the_state():
    flight = Flight(Track(steps=3, end=EndReason.COLLISION), Answers())
    flight.fly_to_the_end()
    assert len(flight.track.executed) == 3
    the_end = [told for told in flight.told if told[0] not in ("held", "settled")]
    assert the_end == [
        ("on_end", "Collision"),  # told by the loop itself, at its last step
        ("ending", EndReason.COLLISION),
        ("record_end", EndReason.COLLISION),
        ("ended", "Collision"),
    ]
    [(reason, final_obs, note)] = flight.ends
    assert reason == EndReason.COLLISION and note is None
    # The frame the episode ended on, read once more at the end and patchified.
    last = flight.track.read_frames[-1]
    assert last.truth_mask is not None and final_obs is not None
    expected = patchify_mask(last.truth_mask).reshape(-1).astype(np.uint8)
    assert final_obs.dtype == np.uint8 and np.array_equal(final_obs, expected)


def test_nothing_flies_until_the_sortie_may_and_a_grounded_vehicle_is_read_then():
    flight = Flight(Track(steps=1), Answers(), first_frame=False)
    flight.driver.start()
    wait_for(flight.control.waiting.is_set, what="the driver to ask to fly")
    assert flight.track.read_frames == [] and flight.told == []
    flight.control.may_fly.set()
    wait_for(flight.control.over.is_set, what="the sortie to end")
    assert len(flight.track.read_frames) == 2  # the first frame, then the final one


def test_a_hold_is_reported_once_per_step_and_reason():
    holds = (Hold("no overseer"), Hold("no overseer"), Hold("timeout"), Hold("timeout"))
    flight = Flight(Track(steps=2), Answers(*holds, Decision(DecisionOrigin.AUTO), Hold("timeout")))
    flight.fly_to_the_end()
    assert flight.events == [
        ("hold", 0, {"reason": "no overseer"}),
        ("hold", 0, {"reason": "timeout"}),
        ("hold", 1, {"reason": "timeout"}),  # a new step: told again
    ]
    assert flight.hub.of_type("hold") == [
        {"type": "hold", "t": 0, "reason": "no overseer"},
        {"type": "hold", "t": 0, "reason": "timeout"},
        {"type": "hold", "t": 1, "reason": "timeout"},
    ]
    assert flight.track.holds == ["no overseer"] * 2 + ["timeout"] * 3  # every hold holds
    assert [k for k, _ in flight.told].count("held") == 5
    assert [k for k, _ in flight.told].count("settled") == 2


def test_a_sortie_stopped_before_it_flies_ends_with_its_stop_reason():
    flight = Flight(Track(steps=5), Answers())
    flight.driver.start()
    flight.control.stop("stopped by olga")
    wait_for(flight.control.over.is_set, what="the stopped sortie to end")
    assert flight.track.executed == [] and flight.ends == [(None, None, "stopped by olga")]
    assert flight.told == [
        ("on_end", "stopped by olga"),
        ("ending", None),
        ("record_end", None),
        ("ended", "stopped by olga"),
    ]


def test_the_hold_of_a_stop_is_not_reported():
    flight = Flight(Track(steps=5))  # stopped while its first step is decided
    flight.fly_to_the_end()
    assert flight.events == [] and flight.hub.of_type("hold") == []
    assert flight.track.holds == ["closed"] and flight.track.executed == []
    assert ("held", "closed") in flight.told
    assert flight.ends == [(None, None, "stopped by olga")]


def test_a_loop_that_raises_ends_the_sortie_with_the_error():
    track = Track(steps=5)
    track.fail_with = RuntimeError("link lost mid-command")
    flight = Flight(track, Answers())
    flight.fly_to_the_end()
    note = "error: RuntimeError: link lost mid-command"
    assert ("failed", note) in flight.told
    assert flight.ends == [(None, None, note)]
    assert flight.told[-1] == ("ended", note)


def test_auto_mode_is_paced():
    flight = Flight(Track(steps=4), Answers(), pace_hz=20.0)
    started = time.monotonic()
    flight.fly_to_the_end()
    # The first step flies at once, each of the next three a period later (at least).
    assert time.monotonic() - started >= 3 / 20.0
