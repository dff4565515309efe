"""bench.paper.stats: mean, std, t intervals, verdicts, moving average."""

from __future__ import annotations

import numpy as np
import pytest

from bench.paper.stats import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    StatsError,
    Summary,
    direction_verdict,
    moving_average,
    paired_t_interval,
    sample_std,
    summarise,
    t_interval,
    t_quantile_975,
    within_verdict,
)


def test_summary_matches_numpy_and_the_t_interval_formula():
    x = [3.0, 7.0, 1.0, 9.0, 5.0, 4.0]
    s = summarise(x)
    assert s.n == 6
    assert s.mean == pytest.approx(np.mean(x))
    assert s.std == pytest.approx(np.std(x, ddof=1))
    half = 2.5706 * np.std(x, ddof=1) / np.sqrt(6)  # t_{0.975, 5}
    assert s.ci95 == pytest.approx((np.mean(x) - half, np.mean(x) + half))


def test_one_statistic_has_one_interval_wherever_it_is_computed():
    # No resampling stream: the novice's interval is the same in every table.
    x = np.random.default_rng(0).normal(size=5)
    assert t_interval(x) == t_interval(list(x)) == summarise(x).ci95


def test_t_interval_covers_the_true_mean_at_five_seeds():
    rng = np.random.default_rng(42)
    hits = sum(
        lo <= 2.0 <= hi for lo, hi in (t_interval(rng.normal(loc=2.0, size=5)) for _ in range(400))
    )
    # Nominal 95 %: a percentile bootstrap at n = 5 covers only ~85 %.
    assert 0.91 <= hits / 400 <= 0.99


def test_single_value_has_zero_width_interval_and_zero_std():
    s = summarise([4.0])
    assert s.ci95 == (4.0, 4.0)
    assert s.std == 0.0
    assert sample_std([2.0]) == 0.0


def test_empty_or_nan_is_refused():
    with pytest.raises(StatsError):
        summarise([])
    with pytest.raises(StatsError):
        summarise([1.0, float("nan")])


def test_moving_average_trailing_window():
    flags = [1, 0, 0, 1, 1, 1]
    ma = moving_average(flags, 2)
    assert ma == pytest.approx([1.0, 0.5, 0.0, 0.5, 1.0, 1.0])
    assert moving_average([], 5) == []
    with pytest.raises(StatsError):
        moving_average(flags, 0)


def test_the_paired_t_interval_at_five_seeds() -> None:
    a, b = [30.0, 25.0, 40.0, 20.0, 35.0], [17.0, 18.0, 20.0, 15.0, 16.0]
    t = paired_t_interval(a, b)
    # d = 13, 7, 20, 5, 19: mean 12.8, s_d 6.797, t_{0.975,4} = 2.776 -> half-width 8.44.
    assert t.mean == pytest.approx(12.8) and t.ci95[0] == pytest.approx(4.3605, abs=1e-3)
    assert direction_verdict(t) == HOLDS
    assert direction_verdict(paired_t_interval(b, a)) == FAILS
    # A sign that differs across seeds keeps zero inside: the verdict cannot hold.
    mixed = paired_t_interval([1.0, -3.0, 2.0, 4.0, -1.0], [0.0] * 5)
    assert direction_verdict(mixed) == INCONCLUSIVE
    assert direction_verdict(paired_t_interval([5.0], [1.0])) == INCONCLUSIVE  # one seed
    assert t_quantile_975(4) == pytest.approx(2.7764)
    assert t_quantile_975(60) == pytest.approx(2.0003, abs=1e-3)
    with pytest.raises(StatsError):
        paired_t_interval([1.0, 2.0], [1.0])


def test_within_verdict_is_an_equivalence_test():
    def d(lo: float, hi: float, n: int = 5) -> Summary:
        return Summary(n=n, mean=(lo + hi) / 2, std=1.0, ci95=(lo, hi))

    assert within_verdict(d(-0.5, 0.5), 1.0) == HOLDS
    assert within_verdict(d(2.0, 3.0), 1.0) == FAILS  # a clear gain: not flat
    assert within_verdict(d(-3.0, -1.5), 1.0) == FAILS  # a clear loss: not flat either
    # Contains zero but reaches past the margin: "no evidence of a gain" is not "flat".
    assert within_verdict(d(-0.5, 4.0), 1.0) == INCONCLUSIVE
    assert within_verdict(d(0.0, 0.0, n=1), 1.0) == INCONCLUSIVE
    with pytest.raises(StatsError):
        within_verdict(d(0.0, 0.0), 0.0)
