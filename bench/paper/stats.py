"""Summary statistics of the protocol: mean, sample std, Student t intervals, verdicts.

Every interval is a t interval (one-sample on a mean, paired on per-seed differences):
at n = 5 seeds a percentile bootstrap is too narrow (it treats the sample's spread as
known), and a t interval needs no resampling stream, so one statistic has one interval
wherever a table shows it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class StatsError(ValueError):
    """Statistics asked of an empty or non-finite sample."""


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation and 95 % t interval of the mean of a sample."""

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


def t_interval(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """95 % Student t interval of the mean: xbar +- t_{0.975, n-1} s / sqrt(n).

    No resampling stream: the same values give the same interval wherever they appear
    (the novice's interval is one interval in every table). A single value gives the
    degenerate interval (v, v): one seed carries no information about run-to-run spread,
    and the report says so rather than inventing a width.
    """
    x = _as_sample(values)
    mean = float(x.mean())
    if x.size == 1:
        return mean, mean
    half = t_quantile_975(x.size - 1) * sample_std(x) / float(np.sqrt(x.size))
    return mean - half, mean + half


def summarise(values: Sequence[float] | np.ndarray) -> Summary:
    """Mean, sample std and the 95 % t interval of the mean of ``values``."""
    x = _as_sample(values)
    return Summary(n=int(x.size), mean=float(x.mean()), std=sample_std(x), ci95=t_interval(x))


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


# Student t quantiles t_{0.975, df} for df = 1..30 (beyond, the Cornish-Fisher expansion
# below is within 1e-4); the package set carries no scipy, and a table is exact.
_T975 = (
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)  # fmt: skip


def t_quantile_975(df: int) -> float:
    """t_{0.975, df}, the two-sided 95 % critical value of Student's t with ``df`` dof."""
    if df < 1:
        raise StatsError(f"a t interval needs at least 1 degree of freedom, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def paired_t_interval(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> Summary:
    """Mean and 95 % paired t-interval of the per-seed difference a - b.

        d_i = a_i - b_i,  dbar +- t_{0.975, n-1} s_d / sqrt(n)

    Honest at n = 5 where a percentile bootstrap is not: the bootstrap's interval is too
    narrow for so few seeds (it ignores that s_d itself is uncertain); t's heavier tails
    carry that. One pair gives the degenerate interval (d, d): no spread is known.
    """
    x, y = _as_sample(a), _as_sample(b)
    if x.shape != y.shape:
        raise StatsError(f"paired samples differ in size: {x.size} vs {y.size}")
    return summarise(x - y)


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


def within_verdict(diff: Summary, margin: float) -> Verdict:
    """Three-valued verdict on "no effect": |difference| < ``margin`` (an equivalence test).

    holds: the whole CI95 lies inside (-margin, margin); does not hold: it lies wholly
    outside [-margin, margin] (a clear effect); inconclusive: it straddles a bound, or one
    seed (no spread). An interval that merely contains zero proves no absence of effect.
    """
    if margin <= 0:
        raise StatsError(f"an equivalence margin must be > 0, got {margin}")
    if diff.n < 2:
        return INCONCLUSIVE
    lo, hi = diff.ci95
    if -margin < lo and hi < margin:
        return HOLDS
    if lo > margin or hi < -margin:
        return FAILS
    return INCONCLUSIVE
