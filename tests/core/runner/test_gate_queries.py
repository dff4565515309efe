"""The decision gate asked to demonstrate: answer, skip, the veto hold, timeouts, refusals."""

from __future__ import annotations

import threading

import pytest

from core.actions import ActionSwitches, distinct_motions
from core.queries import QueryAnswer, QueryAsk
from core.runner import Decision, DecisionConflictError, DecisionGate, DecisionOrigin, GateMode
from core.runner.gate import HOLD_NO_OVERSEER, HOLD_TIMEOUT, NotAQueryError, OpenStep
from core.runner.types import Hold
from tests.core.runner.test_gate import request, wait_open

ASK = QueryAsk(t=0, rule="Q1", score=0.5, probability=0.125)
UP = (0, 1, 1, 1)


def ask_in_thread(gate: DecisionGate, t: int = 0) -> tuple[threading.Thread, list]:
    out: list = []
    ask = QueryAsk(t=t, rule=ASK.rule, score=ASK.score, probability=ASK.probability)
    thread = threading.Thread(
        target=lambda: out.append(gate.demonstrate(request(t), ask)), daemon=True
    )
    thread.start()
    return thread, out


def present(mode: GateMode = GateMode.GATE, **kw: float) -> DecisionGate:
    gate = DecisionGate(mode, decision_timeout_s=kw.get("timeout", 5.0), veto_window_s=0.3)
    gate.overseer_joined()
    return gate


@pytest.mark.timeout(20)
def test_an_answered_query_flies_the_motion_and_carries_the_ask():
    gate = present()
    opened: list[OpenStep] = []
    gate.on_open = opened.append
    thread, out = ask_in_thread(gate)
    wait_open(gate, 0)
    assert gate.open_step is not None and gate.open_step.is_query
    assert gate.open_step.motions == tuple(distinct_motions(ActionSwitches()))
    assert len(gate.open_step.motions) == 8
    result = gate.answer(0, motion=UP, user_id=7)
    thread.join(5)
    (decision,) = out
    assert isinstance(decision, Decision) and decision.origin is DecisionOrigin.HUMAN
    assert decision.human_action == UP and decision.decided_by == 7
    assert decision.demonstrated and not decision.intervened
    assert decision.query == result and result.answer is QueryAnswer.DEMONSTRATED
    assert result.ask.rule == "Q1" and result.ask.probability == 0.125
    assert result.latency_ms is not None and result.latency_ms >= 0
    assert [o.is_query for o in opened] == [True]
    with pytest.raises(DecisionConflictError, match="already answered"):
        gate.answer(0, motion=UP)  # a double answer
    with pytest.raises(DecisionConflictError):
        gate.answer(1, motion=UP)  # a step never opened


@pytest.mark.timeout(20)
def test_a_skip_is_no_label_and_the_step_is_then_decided_as_usual():
    gate = present()
    opened: list[OpenStep] = []
    gate.on_open = opened.append
    thread, out = ask_in_thread(gate)
    wait_open(gate, 0)
    gate.answer(0, motion=None)
    wait_for_plain_step(gate, 0)
    assert [o.is_query for o in opened] == [True, False]  # proposal shown after the skip
    with pytest.raises(DecisionConflictError, match="already answered"):
        gate.answer(0, motion=None)  # a second skip of the same query
    gate.submit(0, human_action=(1, 2, 1, 1), user_id=3)
    thread.join(5)
    (decision,) = out
    assert decision.intervened and not decision.demonstrated
    assert decision.query is not None and decision.query.answer is QueryAnswer.SKIPPED


@pytest.mark.timeout(20)
def test_veto_mode_a_query_has_no_countdown_and_holds_till_answered_and_a_skip_restarts_it():
    gate = present(GateMode.VETO, timeout=0.4)
    thread, out = ask_in_thread(gate)
    wait_open(gate, 0)
    assert gate.open_step is not None and gate.open_step.countdown_ends_at is None
    gate.stop_countdown(0)  # a key press during the query stops nothing for later
    thread.join(5)
    assert out == [Hold(HOLD_TIMEOUT)]  # the window (0.3 s) passed: it did not fly
    thread, out = ask_in_thread(gate)  # the loop's retry asks again
    wait_open(gate, 0)
    gate.answer(0, motion=None)
    wait_for_plain_step(gate, 0)
    step = gate.open_step
    assert step is not None and step.countdown_ends_at is not None  # a fresh countdown
    thread.join(5)
    (decision,) = out
    assert decision.origin is DecisionOrigin.TIMEOUT and decision.query.answer == "skipped"


@pytest.mark.timeout(20)
def test_a_query_with_nobody_there_or_unanswered_holds():
    gate = DecisionGate(GateMode.GATE, decision_timeout_s=0.2)
    thread, out = ask_in_thread(gate)
    thread.join(5)
    assert out == [Hold(HOLD_NO_OVERSEER)]
    gate.overseer_joined()
    thread, out = ask_in_thread(gate, t=1)
    thread.join(5)
    assert out == [Hold(HOLD_TIMEOUT)]
    assert gate.open_step is None
    with pytest.raises(DecisionConflictError):
        gate.answer(1, motion=UP)  # too late: the step holds


@pytest.mark.timeout(20)
def test_refused_answers_and_approvals_change_nothing():
    gate = present()
    thread, out = ask_in_thread(gate)
    wait_open(gate, 0)
    with pytest.raises(DecisionConflictError, match="is a query"):
        gate.submit(0, human_action=None)  # approving what the overseer has not seen
    with pytest.raises(NotAQueryError, match="not a motion"):
        gate.answer(0, motion=(2, 2, 1, 1))  # two branches: not flown under first-wins
    with pytest.raises(ValueError):
        gate.answer(0, motion=(3, 1, 1, 1))  # no action at all
    assert out == [] and gate.open_step is not None and gate.open_step.is_query
    gate.answer(0, motion=UP)
    thread.join(5)
    assert out[0].human_action == UP
    t2, out2 = decide_plain(gate, 1)
    with pytest.raises(NotAQueryError, match="not a query"):
        gate.answer(1, motion=UP)
    gate.submit(1, human_action=None)
    t2.join(5)
    assert isinstance(out2[0], Decision) and out2[0].query is None


def decide_plain(gate: DecisionGate, t: int) -> tuple[threading.Thread, list]:
    out: list = []
    thread = threading.Thread(target=lambda: out.append(gate.decide(request(t))), daemon=True)
    thread.start()
    wait_for_plain_step(gate, t)
    return thread, out


def wait_for_plain_step(gate: DecisionGate, t: int) -> None:
    from tests.polling import wait_for

    wait_for(
        lambda: (
            gate.open_step is not None and gate.open_step.t == t and not gate.open_step.is_query
        ),
        5,
        f"step {t} to open as a plain step",
        interval_s=0.001,
    )
