"""The attentive overseer: every conservative override, plus clearly worse proposals."""

from __future__ import annotations

import pytest

from core.actions import effective_action
from core.overseer import AttentiveOverseer, OverseerConfigError, ScriptedOverseer
from core.sim import InitialCondition, RiverConfig, RiverEnv

HOLD = (1, 1, 1, 1)  # no-op: safe in the middle of the river, but no progress
FORWARD = (1, 1, 0, 1)


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0))


def _centre(env: RiverEnv) -> InitialCondition:
    for s in range(40, 500, 10):
        if all(abs(s - b.s_m) > b.half_length_m + 30 for b in env.river.bridges):
            return InitialCondition.on_river(env.river, float(s), lateral_m=0.0)
    raise AssertionError("no bridge-free stretch")


def test_a_safe_but_clearly_worse_proposal_is_corrected_only_by_the_attentive_model(env):
    env.reset(options={"ic": _centre(env)})
    conservative = ScriptedOverseer(seed=0).decide(env, HOLD, [])
    attentive = AttentiveOverseer(seed=0).decide(env, HOLD, [])
    assert not conservative.intervene  # safe, and no sway / stall pattern yet
    assert attentive.intervene and attentive.reason.startswith("worse:")
    best = ScriptedOverseer(seed=0).best_action(env)
    assert attentive.human_action == best
    assert effective_action(best, env.config.switches) != effective_action(
        HOLD, env.config.switches
    )


def test_the_best_proposal_is_approved_and_the_margin_is_checked(env):
    env.reset(options={"ic": _centre(env)})
    best = ScriptedOverseer(seed=0).best_action(env)
    assert not AttentiveOverseer(seed=0).decide(env, best, []).intervene
    # A margin larger than any score gap turns the extra rule off.
    assert not AttentiveOverseer(seed=0, margin=1e9).decide(env, HOLD, []).intervene
    with pytest.raises(OverseerConfigError, match="margin"):
        AttentiveOverseer(margin=0.0)


def test_recording_labels_changes_no_decision_and_keeps_one_label_per_call(env):
    env.reset(options={"ic": _centre(env)})
    plain, labelled = AttentiveOverseer(seed=3), AttentiveOverseer(seed=3, record_labels=True)
    for action in (HOLD, FORWARD, HOLD):
        assert plain.decide(env, action, []) == labelled.decide(env, action, [])
    assert labelled.labels is not None and len(labelled.labels) == 3
    assert plain.labels is None
