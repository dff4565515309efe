"""Query rules: their rates, their inclusion probabilities, the gap, the motion entropy."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import ActionSwitches, distinct_motions
from core.queries import (
    EntropyProportional,
    QueryContext,
    QuerySettings,
    QuerySettingsError,
    StratifiedRandom,
    make_rule,
    motion_entropy,
)
from core.queries.rules import motion_probabilities

UNIFORM = np.full((4, 3), 1 / 3)
CONFIDENT_UP = np.array([[0.98, 0.01, 0.01], [1 / 3] * 3, [1 / 3] * 3, [1 / 3] * 3])


def ctx(t: int, probs: np.ndarray = UNIFORM) -> QueryContext:
    return QueryContext(t=t, probs=probs, features=None, obs=np.zeros(256, np.uint8))


def asked_steps(rule: StratifiedRandom | EntropyProportional, n: int, probs=UNIFORM, seed=0):
    rng = np.random.default_rng(seed)
    last, out = None, []
    for t in range(n):
        ask = rule.consider(ctx(t, probs), last, rng)
        if ask is not None:
            out.append(ask)
            last = t
    return out


def test_motion_probabilities_sum_to_one_over_the_eight_default_motions() -> None:
    pm = motion_probabilities(UNIFORM, ActionSwitches())
    assert pm.shape == (len(distinct_motions(ActionSwitches())),) == (8,)
    assert pm.sum() == pytest.approx(1.0)


def test_a_confident_first_branch_leaves_little_motion_entropy() -> None:
    # Under first_branch_wins the other branches' spread is no uncertainty about the motion.
    assert motion_entropy(CONFIDENT_UP) < 0.2 < motion_entropy(UNIFORM)


def test_q1_asks_once_per_stratum_never_closer_than_the_gap() -> None:
    asks = asked_steps(StratifiedRandom(min_gap=5), 1000)
    assert len(asks) == 100  # strata of 2g = 10 steps
    ts = [a.t for a in asks]
    assert min(np.diff(ts)) >= 5
    assert all(a.probability == pytest.approx(0.1) for a in asks)
    # Positions within strata are spread, not always the first step of a stratum.
    assert len({t % 10 for t in ts}) >= 5


def test_q2_asks_at_the_nominal_rate_and_prefers_uncertain_steps() -> None:
    rule = EntropyProportional(min_gap=1)
    rng = np.random.default_rng(1)
    uncertain = confident = 0
    for t in range(4000):
        probs = UNIFORM if t % 2 else CONFIDENT_UP
        ask = rule.consider(ctx(t, probs), None, rng)
        if ask is not None:
            uncertain += t % 2
            confident += 1 - t % 2
            assert ask.probability == pytest.approx(min(1.0, ask.probability))
    assert uncertain > 2 * confident > 0  # eps keeps confident steps reachable
    assert (uncertain + confident) / 4000 == pytest.approx(0.5, abs=0.05)


def test_q2_inverse_probability_weights_recover_the_step_count() -> None:
    rule = EntropyProportional(min_gap=1)
    rng = np.random.default_rng(2)
    weights = []
    for t in range(20000):
        probs = UNIFORM if t % 3 else CONFIDENT_UP
        ask = rule.consider(ctx(t, probs), None, rng)
        if ask is not None:
            weights.append(1 / ask.probability)
    assert sum(weights) == pytest.approx(20000, rel=0.05)


def test_settings_refuse_bad_values_with_a_reason() -> None:
    with pytest.raises(QuerySettingsError, match="unknown query rule"):
        QuerySettings(rule="Q9")
    with pytest.raises(QuerySettingsError, match="label_budget"):
        QuerySettings(rule="Q1", label_budget=-1)
    with pytest.raises(QuerySettingsError, match="min_gap"):
        QuerySettings(rule="Q1", min_gap=0)
    assert QuerySettings(rule="q2").rule == "Q2"
    assert QuerySettings.from_dict({"rule": "Q1", "min_gap": 3}).to_dict() == {
        "rule": "Q1",
        "label_budget": 150,
        "min_gap": 3,
    }
    with pytest.raises(QuerySettingsError):
        make_rule(QuerySettings())
