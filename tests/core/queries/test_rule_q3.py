"""Q3 (uncertainty x novelty): the rate, the spread over states, the weights, the fallback."""

from __future__ import annotations

import numpy as np
import pytest

from core.queries import (
    EntropyProportional,
    QueryContext,
    QuerySettings,
    UncertainNovel,
    make_rule,
)

UNIFORM = np.full((4, 3), 1 / 3)


def ctx(t: int, features: np.ndarray | None, probs: np.ndarray = UNIFORM) -> QueryContext:
    return QueryContext(t=t, probs=probs, features=features, obs=np.zeros(256, np.uint8))


def test_q3_is_made_by_name_and_asks_at_about_the_nominal_rate() -> None:
    rule = make_rule(QuerySettings(rule="Q3", min_gap=5))
    assert isinstance(rule, UncertainNovel) and rule.name == "Q3"
    rng = np.random.default_rng(0)
    feats = np.random.default_rng(1).normal(size=(3000, 8))
    last, n = None, 0
    for t in range(3000):
        ask = rule.consider(ctx(t, feats[t]), last, rng)
        if ask is not None:
            assert t - (last if last is not None else -99) >= 5
            assert 0 < ask.probability <= 1
            last, n = t, n + 1
    assert 0.05 < n / 3000 < 0.12  # rho = 1/10, the gap rejects a few


def _rare_share(rule: UncertainNovel | EntropyProportional) -> float:
    """Share of the asks on a rare state (10 % of the steps) among two equally uncertain
    kinds of state: a tight cluster visited 90 % of the time and a distant rare one."""
    rng = np.random.default_rng(3)
    common, rare = np.zeros(4), np.full(4, 5.0)
    jitter = np.random.default_rng(4)
    asked = {"common": 0, "rare": 0}
    last = None
    for t in range(2000):
        is_rare = t % 10 == 0
        f = (rare if is_rare else common) + 0.01 * jitter.normal(size=4)
        if rule.consider(ctx(t, f), last, rng) is not None:
            asked["rare" if is_rare else "common"] += 1
            last = t
    return asked["rare"] / (asked["rare"] + asked["common"])


def test_q3_spreads_queries_over_states_where_entropy_alone_would_not() -> None:
    # Once the cluster has been asked, its novelty falls; the rare state's share of the
    # asks rises well above its 10 % share of the steps. Q2 (entropy alone) stays at ~10 %.
    q2, q3 = _rare_share(EntropyProportional(min_gap=2)), _rare_share(UncertainNovel(min_gap=2))
    assert q2 < 0.13
    assert q3 > 1.5 * q2


def test_q3_weights_recover_the_step_count() -> None:
    rule = UncertainNovel(min_gap=1)
    rng = np.random.default_rng(5)
    feats = np.random.default_rng(6).normal(size=(4000, 4))
    w = [
        1 / a.probability
        for t in range(4000)
        if (a := rule.consider(ctx(t, feats[t]), None, rng)) is not None
    ]
    assert sum(w) == pytest.approx(4000, rel=0.1)


def test_q3_without_features_is_entropy_proportional() -> None:
    confident = np.array([[0.98, 0.01, 0.01], [1 / 3] * 3, [1 / 3] * 3, [1 / 3] * 3])
    rule = UncertainNovel(min_gap=1)
    rng = np.random.default_rng(7)
    hits = [0, 0]
    for t in range(4000):
        if rule.consider(ctx(t, None, UNIFORM if t % 2 else confident), None, rng) is not None:
            hits[t % 2] += 1
    assert hits[1] > 2 * hits[0] > 0
