"""The gate's statistics against closed forms and known tables, and the rule's edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.learn.gate_statistics import (
    GateRuleError,
    SequentialRule,
    paired_t_test,
    regularized_beta,
    safety_test,
    simulated_power,
    student_t_cdf,
    student_t_quantile,
)


@pytest.mark.parametrize(
    ("t", "df", "expected"),
    [
        (1.0, 1, 0.5 + math.atan(1.0) / math.pi),  # Cauchy
        (2.0, 2, 0.5 + 2.0 / (2.0 * math.sqrt(2.0 + 4.0))),  # df = 2 closed form
        (1.812461, 10, 0.95),  # t tables
        (-2.228139, 10, 0.025),
        (2.5758293, 1e7, 0.995),  # the normal limit
        (0.0, 7, 0.5),
    ],
)
def test_the_t_distribution_matches_closed_forms_and_tables(t, df, expected):
    assert student_t_cdf(t, df) == pytest.approx(expected, abs=2e-6)


def test_the_quantile_inverts_the_cdf_and_the_beta_function_has_its_symmetry():
    for p, df in ((0.05, 191), (0.001, 63), (0.975, 3)):
        assert student_t_cdf(student_t_quantile(p, df), df) == pytest.approx(p, abs=1e-9)
    a, b, x = 2.5, 0.5, 0.3
    assert regularized_beta(a, b, x) == pytest.approx(1 - regularized_beta(b, a, 1 - x))
    assert regularized_beta(1.0, 1.0, 0.42) == pytest.approx(0.42)  # uniform


def test_the_paired_test_reads_the_direction_of_the_differences():
    ref = [10.0, 12.0, 8.0, 15.0, 11.0, 9.0]
    worse = paired_t_test([r - 3 + 0.5 * (i % 2) for i, r in enumerate(ref)], ref)
    assert worse.mean_difference < 0 and worse.p_worse < 0.001 and worse.p_better > 0.999
    d = np.array([-3, -2.5, -3, -2.5, -3, -2.5])
    t = d.mean() / (d.std(ddof=1) / math.sqrt(6))
    assert worse.t == pytest.approx(t)
    assert worse.p_worse == pytest.approx(student_t_cdf(t, 5))
    better = paired_t_test([r + 1 for r in ref], ref)  # every pair +1: sd 0, sign certain
    assert better.t is None and better.p_better == 0.0 and better.p_worse == 1.0
    same = paired_t_test(ref, ref)
    assert same.p_worse == same.p_better == 0.5
    one = paired_t_test([0.0], [20.0])  # one pair is no evidence
    assert one.p_worse == one.p_better == 1.0
    with pytest.raises(ValueError, match="equal"):
        paired_t_test([1.0, 2.0], [1.0])


def test_mcnemar_counts_only_the_discordant_pairs():
    cand = [True] * 10 + [False] * 10
    ref = [False] * 8 + [True] * 2 + [False] * 10  # 8 candidate-only, 0 reference-only
    s = safety_test(cand, ref)
    assert (s.candidate_only, s.reference_only) == (8, 0)
    assert s.p_worse == pytest.approx(0.5**8)
    even = safety_test([True, False, True, False], [False, True, True, False])
    assert even.p_worse == pytest.approx(0.75)  # b = c = 1: P(X >= 1), X ~ Bin(2, 1/2)
    assert safety_test([True, True], [True, True]).p_worse == 1.0  # no discordant pair


def test_the_rule_refuses_bad_settings_and_splits_the_episodes_into_looks():
    assert SequentialRule(looks=3).look_sizes(192) == [64, 128, 192]
    assert SequentialRule(looks=3).look_sizes(2) == [1, 2]
    assert SequentialRule(looks=1).look_sizes(5) == [5]
    for bad in (
        {"alpha": 0.0},
        {"alpha": 1.5},
        {"interim_alpha": 0.1, "alpha": 0.05},
        {"relative_floor": 1.2},
        {"relative_floor": math.nan},
        {"looks": 0},
    ):
        with pytest.raises(GateRuleError):
            SequentialRule(**bad)


def test_the_simulated_power_rises_with_the_drop_and_the_sample():
    rng = np.random.default_rng(3)
    spread = rng.gamma(1.5, 10.0, size=192).tolist()  # skewed, like episode rewards
    rule = SequentialRule()
    none, small, big = (simulated_power(spread, rule, drop=d) for d in (0.0, 0.1, 0.3))
    assert none < 0.1 < small < big and big > 0.95
    # Fewer episodes, less power; the same seed, the same figure.
    assert simulated_power(spread[:48], rule, drop=0.2) < simulated_power(spread, rule, drop=0.2)
    assert simulated_power(spread, rule, drop=0.2) == simulated_power(spread, rule, drop=0.2)
    assert simulated_power([5.0], rule, drop=0.5) == 0.0  # one episode cannot be tested
