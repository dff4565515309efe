"""The HITL buffer contract: step invariants, D_pref membership and buffer totals."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from core.actions import NOOP, InvalidActionError
from core.buffer import BufferError, HitlBuffer, HitlStep
from core.end_reasons import EndReason
from tests.exact import raises_exactly

OBS = np.zeros(256, dtype=np.uint8)
LEFT = (1, 0, 1, 1)
FORWARD = (1, 1, 0, 1)


def approved(action=FORWARD, **kw) -> HitlStep:
    return HitlStep(OBS, action, None, action, False, **kw)


def override(agent=FORWARD, human=LEFT, **kw) -> HitlStep:
    return HitlStep(OBS, agent, human, human, True, **kw)


def test_executed_action_must_follow_the_decision() -> None:
    with pytest.raises(BufferError, match="human's"):
        HitlStep(OBS, FORWARD, LEFT, FORWARD, True)
    with pytest.raises(BufferError, match="agent's"):
        HitlStep(OBS, FORWARD, None, LEFT, False)
    with pytest.raises(BufferError, match="needs the human action"):
        HitlStep(OBS, FORWARD, None, FORWARD, True)


def test_a_relabelled_step_keeps_the_flown_action() -> None:
    # A missed intervention found by an annotator: a^h is new, a^e is what was flown.
    step = HitlStep(OBS, FORWARD, LEFT, FORWARD, True, relabelled=True)
    assert step.is_preference and step.executed_action == FORWARD


@pytest.mark.parametrize("obs", [np.zeros(255), np.zeros((16, 16)), np.full(256, 2)])
def test_bad_observations_are_refused(obs) -> None:
    with pytest.raises(BufferError):
        HitlStep(obs, NOOP, None, NOOP, False)


def test_actions_are_validated_and_end_reasons_coerced() -> None:
    with pytest.raises(InvalidActionError):
        HitlStep(OBS, (1, 1, 1, 3), None, (1, 1, 1, 3), False)
    step = approved(done=True, end_reason="Idle")
    assert step.end_reason is EndReason.IDLE


def test_preference_set_is_intervened_and_different() -> None:
    assert override().is_preference
    assert not override(agent=LEFT, human=LEFT).is_preference  # same action: no pair
    assert not approved().is_preference


def test_buffer_totals_and_prefix() -> None:
    buf = HitlBuffer()
    buf.append_episode([approved(), override(), approved()])
    buf.append_episode([override(agent=LEFT, human=LEFT), approved()])
    assert buf.n_steps == 5
    assert buf.n_interventions == 2
    assert buf.n_preferences == 1
    assert buf.intervention_rate == pytest.approx(0.4)
    first = buf.prefix(1)
    assert first.n_steps == 3 and buf.n_steps == 5
    with pytest.raises(BufferError):
        buf.append_episode([])
    assert HitlBuffer().intervention_rate == 0.0


@pytest.mark.parametrize(
    ("obs", "message"),
    [
        (np.zeros(255), "obs must have shape (256,), got (255,)"),
        (np.zeros((16, 16)), "obs must have shape (256,), got (16, 16)"),
        (np.full(256, 2), "obs must hold 0/1 patch bits"),
        (np.full(256, -1), "obs must hold 0/1 patch bits"),
    ],
)
def test_bad_observations_say_what_is_wrong(obs, message) -> None:
    with raises_exactly(BufferError, message):
        HitlStep(obs, NOOP, None, NOOP, False)


def test_refusals_say_which_rule_was_broken() -> None:
    human_flies = "on an intervened or demonstrated step the executed action is the human's"
    with raises_exactly(BufferError, human_flies):
        HitlStep(OBS, FORWARD, LEFT, FORWARD, True)
    with raises_exactly(BufferError, human_flies):
        HitlStep(OBS, FORWARD, LEFT, FORWARD, False, demonstrated=True)
    with raises_exactly(BufferError, "on an approved step the executed action is the agent's"):
        HitlStep(OBS, FORWARD, None, LEFT, False)
    with raises_exactly(BufferError, "an intervened step needs the human action"):
        HitlStep(OBS, FORWARD, None, FORWARD, True)
    with raises_exactly(BufferError, "an episode needs at least one step"):
        HitlBuffer().append_episode([])
    with raises_exactly(BufferError, "a step is an answered query or an intervention, not both"):
        HitlStep(OBS, FORWARD, LEFT, LEFT, True, demonstrated=True)
    with raises_exactly(BufferError, "an answered query needs the demonstrated action"):
        HitlStep(OBS, FORWARD, None, FORWARD, False, demonstrated=True)
    with raises_exactly(BufferError, "query_probability must be in (0, 1], got 0.0"):
        HitlStep(OBS, FORWARD, LEFT, LEFT, False, demonstrated=True, query_probability=0.0)


def test_an_answered_query_is_a_weighted_label_and_no_intervention() -> None:
    demo = HitlStep(OBS, FORWARD, LEFT, LEFT, False, demonstrated=True, query_probability=0.25)
    approved = HitlStep(OBS, FORWARD, None, FORWARD, False)
    override = HitlStep(OBS, FORWARD, LEFT, LEFT, True)
    assert (demo.label_weight, override.label_weight, approved.label_weight) == (4.0, 1.0, 0.0)
    assert demo.is_label and override.is_label and not approved.is_label
    assert not demo.is_preference  # D_pref stays the paper's: interventions only
    buf = HitlBuffer([[demo, approved, override]])
    assert (buf.n_labels, buf.n_demonstrations, buf.n_interventions) == (2, 1, 1)


def test_a_step_holds_uint8_bits_and_action_tuples_whatever_it_was_given() -> None:
    bits = np.zeros(256, dtype=np.int64)
    bits[::3] = 1  # both values present: the 0/1 check must let a 1 through
    forward: Any = [1, 1, 0, 1]  # callers may pass lists
    left: Any = [1, 0, 1, 1]
    step = HitlStep(bits, forward, left, left, True)
    assert step.obs.dtype == np.uint8
    np.testing.assert_array_equal(step.obs, bits)
    assert step.agent_action == FORWARD and isinstance(step.agent_action, tuple)
    assert step.human_action == LEFT and isinstance(step.human_action, tuple)
    assert step.executed_action == LEFT and isinstance(step.executed_action, tuple)
    assert HitlStep(np.ones(256, dtype=bool), NOOP, None, NOOP, False).obs.sum() == 256


def test_a_step_keeps_its_observation_when_the_caller_reuses_the_array() -> None:
    frame = np.zeros(256, dtype=np.uint8)
    step = HitlStep(frame, FORWARD, None, FORWARD, False)
    frame[:] = 1  # the next observation, written into the same array
    assert step.obs.sum() == 0
