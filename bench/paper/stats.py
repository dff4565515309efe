"""Summary statistics of the protocol: mean, sample std and a seeded percentile bootstrap CI."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_RESAMPLES = 10_000


class StatsError(ValueError):
    """Statistics asked of an empty or non-finite sample."""


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation and 95 % bootstrap interval of the mean of a sample."""

    n: int
    mean: float
    std: float
    ci95: tuple[float, float]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready record."""
        return {"n": self.n, "mean": self.mean, "std": self.std, "ci95": list(self.ci95)}


def _as_sample(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise StatsError("cannot summarise an empty sample")
    if not np.all(np.isfinite(x)):
        raise StatsError(f"sample holds non-finite values: {x.tolist()}")
    return x


def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """Sample standard deviation (ddof=1); 0 for a single value, which has no spread."""
    x = _as_sample(values)
    return float(np.std(x, ddof=1)) if x.size > 1 else 0.0


def bootstrap_ci95(
    values: Sequence[float] | np.ndarray, *, seed: int, resamples: int = DEFAULT_RESAMPLES
) -> tuple[float, float]:
    """Percentile bootstrap 95 % interval of the mean, from a generator seeded ``seed``.

    A single value gives the degenerate interval (v, v): one seed carries no information
    about run-to-run spread, and the report says so rather than inventing a width.
    """
    x = _as_sample(values)
    if resamples < 1:
        raise StatsError(f"resamples must be >= 1, got {resamples}")
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def summarise(
    values: Sequence[float] | np.ndarray, *, seed: int, resamples: int = DEFAULT_RESAMPLES
) -> Summary:
    """Mean, sample std and bootstrap CI95 of the mean of ``values``."""
    x = _as_sample(values)
    return Summary(
        n=int(x.size),
        mean=float(x.mean()),
        std=sample_std(x),
        ci95=bootstrap_ci95(x, seed=seed, resamples=resamples),
    )


def moving_average(flags: Sequence[float] | np.ndarray, window: int) -> list[float]:
    """Trailing moving average over ``window`` samples (shorter at the start of the series).

    The first ``window - 1`` values average what has been seen so far, so the curve starts
    at step 0 instead of hiding the first ``window`` steps.
    """
    if window < 1:
        raise StatsError(f"window must be >= 1, got {window}")
    x = np.asarray(flags, dtype=np.float64).ravel()
    if x.size == 0:
        return []
    csum = np.concatenate([[0.0], np.cumsum(x)])
    ends = np.arange(1, x.size + 1)
    starts = np.maximum(0, ends - window)
    return ((csum[ends] - csum[starts]) / (ends - starts)).tolist()


Verdict = str  # "holds" | "does not hold" | "inconclusive" | "not tested"
HOLDS, FAILS, INCONCLUSIVE, NOT_TESTED = "holds", "does not hold", "inconclusive", "not tested"


def paired_difference(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    seed: int,
    resamples: int = DEFAULT_RESAMPLES,
) -> Summary:
    """Mean and bootstrap CI95 of the per-seed difference a - b (same seeds, same ICs).

    Resampling the paired differences keeps what the two share (river, ICs, sampling
    streams) out of the interval, unlike comparing two independent intervals.
    """
    x, y = _as_sample(a), _as_sample(b)
    if x.shape != y.shape:
        raise StatsError(f"paired samples differ in size: {x.size} vs {y.size}")
    return summarise(x - y, seed=seed, resamples=resamples)


def direction_verdict(diff: Summary, sign: int = 1) -> Verdict:
    """Three-valued verdict on "sign * difference > 0" from its CI95.

    holds: the whole interval lies on the claimed side of zero; does not hold: the whole
    interval lies on the other side; inconclusive: it spans zero, or one seed (no spread).
    """
    if diff.n < 2:
        return INCONCLUSIVE
    lo, hi = sorted((sign * diff.ci95[0], sign * diff.ci95[1]))
    if lo > 0:
        return HOLDS
    if hi < 0:
        return FAILS
    return INCONCLUSIVE
