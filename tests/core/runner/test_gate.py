from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from core.runner import (
    Decision,
    DecisionConflictError,
    DecisionGate,
    DecisionOrigin,
    GateMode,
    Hold,
)
from core.runner.gate import HOLD_ESTOP, HOLD_NO_OVERSEER, HOLD_TIMEOUT
from core.runner.loop import StepRequest
from core.runner.types import Frame, Proposal
from tests.polling import wait_for

PROPOSAL = Proposal((1, 1, 0, 1), -0.5, np.full((4, 3), 1 / 3), 0.1, 1)


def request(t: int) -> StepRequest:
    frame = Frame(t=t, truth_mask=np.zeros((128, 128), np.float32))
    return StepRequest(t, np.zeros(256, np.uint8), PROPOSAL, [], frame, time.monotonic())


def decide_in_thread(gate: DecisionGate, t: int) -> tuple[threading.Thread, list]:
    out: list = []
    thread = threading.Thread(target=lambda: out.append(gate.decide(request(t))), daemon=True)
    thread.start()
    return thread, out


def wait_open(gate: DecisionGate, t: int) -> None:
    wait_for(
        lambda: gate.open_step is not None and gate.open_step.t == t,
        5,
        f"step {t} to open",
        interval_s=0.001,
    )


@pytest.mark.timeout(20)
def test_gate_waits_for_the_overseer_and_takes_an_override():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=5)
    gate.overseer_joined()
    thread, out = decide_in_thread(gate, 0)
    wait_open(gate, 0)
    won = gate.submit(0, human_action=(1, 2, 1, 1), user_id=3)
    thread.join(5)
    assert out == [won]
    assert won.origin == DecisionOrigin.HUMAN and won.human_action == (1, 2, 1, 1)
    assert won.decided_by == 3 and won.intervened
    with pytest.raises(DecisionConflictError, match="no step is open"):
        gate.submit(0, human_action=None)  # late


@pytest.mark.timeout(20)
def test_no_overseer_holds_at_once_and_the_retry_waits():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=0.2)
    assert gate.decide(request(0)) == Hold(HOLD_NO_OVERSEER)
    started = time.monotonic()
    assert gate.decide(request(0)) == Hold(HOLD_NO_OVERSEER)
    assert time.monotonic() - started >= 0.19  # the retry waited for somebody


@pytest.mark.timeout(20)
def test_a_decision_timeout_holds_and_the_step_can_still_be_decided():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=0.1)
    gate.overseer_joined()
    assert gate.decide(request(4)) == Hold(HOLD_TIMEOUT)
    thread, out = decide_in_thread(gate, 4)
    wait_open(gate, 4)
    gate.submit(4, human_action=None)
    thread.join(5)
    assert isinstance(out[0], Decision) and not out[0].intervened


@pytest.mark.timeout(20)
def test_of_racing_overseers_exactly_one_wins():
    for _ in range(20):
        gate = DecisionGate(GateMode.GATE, decision_timeout_s=5)
        gate.overseer_joined()
        thread, out = decide_in_thread(gate, 7)
        wait_open(gate, 7)
        barrier = threading.Barrier(4)
        results: list = []

        def race(action, results=results, barrier=barrier, gate=gate):
            barrier.wait()
            try:
                results.append(gate.submit(7, human_action=action))
            except DecisionConflictError as exc:
                results.append(exc)

        racers = [
            threading.Thread(target=race, args=(a,))
            for a in [(0, 1, 1, 1), (2, 1, 1, 1), None, (1, 0, 1, 1)]
        ]
        for r in racers:
            r.start()
        for r in racers:
            r.join(5)
        thread.join(5)
        winners = [r for r in results if isinstance(r, Decision)]
        assert len(winners) == 1 and out == winners


@pytest.mark.timeout(20)
def test_early_and_wrong_step_decisions_are_refused():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=5)
    gate.overseer_joined()
    with pytest.raises(DecisionConflictError):
        gate.submit(0, human_action=None)
    thread, out = decide_in_thread(gate, 2)
    wait_open(gate, 2)
    with pytest.raises(DecisionConflictError, match="step 2 is"):
        gate.submit(3, human_action=None)
    gate.submit(2, human_action=None)
    thread.join(5)
    assert len(out) == 1


@pytest.mark.timeout(20)
def test_veto_executes_after_the_window_unless_stopped():
    gate = DecisionGate(GateMode.VETO, veto_window_s=0.05, decision_timeout_s=0.3)
    gate.overseer_joined()
    unopposed = gate.decide(request(0))
    assert isinstance(unopposed, Decision) and unopposed.origin == DecisionOrigin.TIMEOUT
    assert not unopposed.intervened
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    gate.stop_countdown(1)
    thread.join(5)
    assert out == [Hold(HOLD_TIMEOUT)]  # stopped countdown -> waits the decision timeout


@pytest.mark.timeout(20)
def test_veto_without_an_overseer_holds():
    gate = DecisionGate(GateMode.VETO, veto_window_s=0.05)
    assert gate.decide(request(0)) == Hold(HOLD_NO_OVERSEER)


@pytest.mark.timeout(20)
def test_estop_releases_a_waiting_step_as_a_hold():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=10)
    gate.overseer_joined()
    thread, out = decide_in_thread(gate, 0)
    wait_open(gate, 0)
    gate.suspend()
    thread.join(5)
    assert out == [Hold(HOLD_ESTOP)]
    assert gate.decide(request(0)) == Hold(HOLD_ESTOP)
    gate.resume()
    thread, out = decide_in_thread(gate, 0)
    wait_open(gate, 0)
    gate.submit(0, human_action=None)
    thread.join(5)
    assert isinstance(out[0], Decision)


def test_bad_gate_settings_are_refused():
    with pytest.raises(ValueError):
        DecisionGate(GateMode.AUTO)
    with pytest.raises(ValueError):
        DecisionGate(GateMode.GATE, decision_timeout_s=0)


class ManualClock:
    """The gate's clock, moved by the test: a countdown ends when the test says so."""

    def __init__(self) -> None:
        self.now = 1_000.0
        self.gate: DecisionGate | None = None

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds
        assert self.gate is not None
        with self.gate._cond:  # wake the waiting step: it re-reads the clock
            self.gate._cond.notify_all()


def veto_gate(clock: ManualClock) -> DecisionGate:
    gate = DecisionGate(GateMode.VETO, veto_window_s=0.2, decision_timeout_s=30, clock=clock)
    clock.gate = gate
    gate.overseer_joined()
    return gate


def fly_unopposed(gate: DecisionGate, clock: ManualClock, t: int) -> None:
    """Step ``t`` opens, nobody acts, its countdown runs out: it flies (the page lags)."""
    thread, out = decide_in_thread(gate, t)
    wait_open(gate, t)
    clock.advance(0.25)
    thread.join(5)
    assert len(out) == 1 and out[0].origin == DecisionOrigin.TIMEOUT


@pytest.mark.timeout(20)
def test_a_late_stop_stops_the_step_that_is_open_and_it_waits_for_the_overseer():
    clock = ManualClock()
    gate = veto_gate(clock)
    fly_unopposed(gate, clock, 0)
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    stop = gate.stop_countdown(0)  # the page still showed step 0
    assert stop.seen_t == 0 and stop.t == 1
    assert gate.open_step is not None and gate.open_step.countdown_stopped
    assert gate.open_step.countdown_ends_at is None
    clock.advance(31)  # far past the window, then past the decision timeout
    thread.join(5)
    assert out == [Hold(HOLD_TIMEOUT)]  # it waited for the overseer; it never flew alone
    thread, out = decide_in_thread(gate, 1)  # the held step is offered again: still stopped
    wait_open(gate, 1)
    assert gate.open_step is not None and gate.open_step.countdown_stopped
    won = gate.submit(1, human_action=(1, 0, 1, 1))
    thread.join(5)
    assert out == [won] and won.origin == DecisionOrigin.HUMAN
    thread, out = decide_in_thread(gate, 2)  # the step after it has its countdown again
    wait_open(gate, 2)
    assert gate.open_step is not None and gate.open_step.countdown_ends_at is not None
    clock.advance(0.25)
    thread.join(5)
    assert out[0].origin == DecisionOrigin.TIMEOUT


@pytest.mark.timeout(20)
def test_a_stop_between_two_steps_makes_the_next_one_wait():
    clock = ManualClock()
    gate = veto_gate(clock)
    fly_unopposed(gate, clock, 0)
    told: list = []
    gate.on_stop = told.append
    stop = gate.stop_countdown(0)  # no step is open
    assert stop.t is None and stop.step is None and told == [stop]
    assert gate.stop_pending
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    assert gate.open_step is not None and gate.open_step.countdown_stopped
    assert not gate.stop_pending  # taken by the step that opened
    clock.advance(31)
    thread.join(5)
    assert out == [Hold(HOLD_TIMEOUT)]


@pytest.mark.timeout(20)
def test_a_late_override_is_not_applied_and_stops_the_open_step():
    clock = ManualClock()
    gate = veto_gate(clock)
    fly_unopposed(gate, clock, 0)
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    with pytest.raises(DecisionConflictError, match=r"step 1 is.*step 1 waits") as refused:
        gate.submit(0, human_action=(1, 0, 1, 1))  # meant for step 0, which already flew
    assert refused.value.stop is not None and refused.value.stop.t == 1
    assert gate.open_step is not None and gate.open_step.countdown_stopped
    clock.advance(1)  # past the window: still waiting, for a decision on step 1 itself
    approval = gate.submit(1, human_action=None)
    thread.join(5)
    assert out == [approval] and not approval.intervened  # the override never reached step 1


@pytest.mark.timeout(20)
def test_a_late_override_between_two_steps_makes_the_next_one_wait():
    clock = ManualClock()
    gate = veto_gate(clock)
    fly_unopposed(gate, clock, 0)
    with pytest.raises(DecisionConflictError, match="the next step waits") as refused:
        gate.submit(0, human_action=(1, 0, 1, 1))
    assert refused.value.stop is not None and refused.value.stop.t is None
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    assert gate.open_step is not None and gate.open_step.countdown_stopped
    gate.submit(1, human_action=None)
    thread.join(5)
    assert isinstance(out[0], Decision) and out[0].origin == DecisionOrigin.HUMAN


@pytest.mark.timeout(20)
def test_a_duplicate_decision_stops_nothing():
    clock = ManualClock()
    gate = veto_gate(clock)
    thread, out = decide_in_thread(gate, 0)
    wait_open(gate, 0)
    gate.submit(0, human_action=None)
    thread.join(5)
    thread, out = decide_in_thread(gate, 1)
    wait_open(gate, 1)
    with pytest.raises(DecisionConflictError) as refused:
        gate.submit(0, human_action=None)  # the same approval again (a second tab)
    assert refused.value.stop is None
    clock.advance(0.25)
    thread.join(5)
    assert out[0].origin == DecisionOrigin.TIMEOUT  # step 1's countdown ran as usual


@pytest.mark.timeout(20)
def test_in_gate_mode_a_stop_or_a_late_decision_changes_nothing():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=5)
    gate.overseer_joined()
    thread, out = decide_in_thread(gate, 3)
    wait_open(gate, 3)
    stop = gate.stop_countdown(2)
    assert stop.t == 3 and gate.open_step is not None and not gate.open_step.countdown_stopped
    with pytest.raises(DecisionConflictError) as refused:
        gate.submit(2, human_action=None)
    assert refused.value.stop is None
    gate.submit(3, human_action=None)
    thread.join(5)
    assert isinstance(out[0], Decision)
