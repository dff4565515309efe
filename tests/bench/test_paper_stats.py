"""bench.paper.stats: mean, std, seeded bootstrap CI, moving average."""

from __future__ import annotations

import numpy as np
import pytest

from bench.paper.stats import StatsError, bootstrap_ci95, moving_average, sample_std, summarise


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
