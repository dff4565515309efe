"""bench.paper.stats: mean, std, seeded bootstrap CI, moving average."""

from __future__ import annotations

import numpy as np
import pytest

from bench.paper.stats import (
    INCONCLUSIVE,
    StatsError,
    bootstrap_ci95,
    direction_verdict,
    moving_average,
    paired_difference,
    paired_t_interval,
    sample_std,
    summarise,
    t_quantile_975,
)


def test_summary_matches_numpy_and_ci_brackets_the_mean():
    x = [3.0, 7.0, 1.0, 9.0, 5.0, 4.0]
    s = summarise(x, seed=1)
    assert s.n == 6
    assert s.mean == pytest.approx(np.mean(x))
    assert s.std == pytest.approx(np.std(x, ddof=1))
    lo, hi = s.ci95
    assert min(x) <= lo < s.mean < hi <= max(x)


def test_bootstrap_is_seeded():
    x = np.random.default_rng(0).normal(size=20)
    assert bootstrap_ci95(x, seed=5) == bootstrap_ci95(x, seed=5)
    assert bootstrap_ci95(x, seed=5) != bootstrap_ci95(x, seed=6)


def test_bootstrap_covers_true_mean_most_of_the_time():
    rng = np.random.default_rng(42)
    hits = 0
    for k in range(200):
        lo, hi = bootstrap_ci95(rng.normal(loc=2.0, size=30), seed=k, resamples=2000)
        hits += lo <= 2.0 <= hi
    assert 0.85 <= hits / 200 <= 0.99


def test_single_value_has_zero_width_interval_and_zero_std():
    s = summarise([4.0], seed=0)
    assert s.ci95 == (4.0, 4.0)
    assert s.std == 0.0
    assert sample_std([2.0]) == 0.0


def test_empty_or_nan_is_refused():
    with pytest.raises(StatsError):
        summarise([], seed=0)
    with pytest.raises(StatsError):
        summarise([1.0, float("nan")], seed=0)


def test_moving_average_trailing_window():
    flags = [1, 0, 0, 1, 1, 1]
    ma = moving_average(flags, 2)
    assert ma == pytest.approx([1.0, 0.5, 0.0, 0.5, 1.0, 1.0])
    assert moving_average([], 5) == []
    with pytest.raises(StatsError):
        moving_average(flags, 0)


def test_the_paired_t_interval_is_wider_than_the_bootstrap_at_five_seeds() -> None:
    a, b = [30.0, 25.0, 40.0, 20.0, 35.0], [17.0, 18.0, 20.0, 15.0, 16.0]
    t = paired_t_interval(a, b)
    # d = 13, 7, 20, 5, 19: mean 12.8, s_d 6.797, t_{0.975,4} = 2.776 -> half-width 8.44.
    assert t.mean == pytest.approx(12.8) and t.ci95[0] == pytest.approx(4.3605, abs=1e-3)
    boot = paired_difference(a, b, seed=0)
    assert t.ci95[0] < boot.ci95[0] and t.ci95[1] > boot.ci95[1]
    # A sign that differs across seeds keeps zero inside: the verdict cannot hold.
    mixed = paired_t_interval([1.0, -3.0, 2.0, 4.0, -1.0], [0.0] * 5)
    assert direction_verdict(mixed) == INCONCLUSIVE
    assert t_quantile_975(4) == pytest.approx(2.7764)
    assert t_quantile_975(60) == pytest.approx(2.0003, abs=1e-3)
    with pytest.raises(StatsError):
        paired_t_interval([1.0, 2.0], [1.0])
