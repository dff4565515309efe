"""The validation gate's statistics: paired tests, a group-sequential rule and its power.

Candidate and reference fly the same episodes (same IC, same sampling stream), so each
episode gives a pair and the gate tests the per-episode differences d_i = c_i - r_i:

- reward and coverage: a one-sided **paired t-test**, t = mean(d) / (sd(d) / sqrt(n)),
  df = n - 1; ``p_worse`` = P(T <= t) (small when the candidate is worse), ``p_better`` =
  P(T >= t);
- safety: an exact one-sided **McNemar** test on the episodes that ended by a safety
  violation for one of the two only: under "equally safe" the candidate-only count b of
  the b + c discordant pairs is Binomial(b + c, 1/2); ``p_worse`` = P(X >= b).

``SequentialRule`` looks at the pairs after each of ``looks`` equal groups of episodes:
an interim look stops on decisive evidence (p < ``interim_alpha``: a fail when worse, a
pass when the reward is better and nothing is worse), the last look fails at p <
``alpha`` or below the relative floors. ``simulated_power`` says how often that rule fails
a candidate whose reward is ``drop`` lower, by simulation from the reference's own
per-episode rewards.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

_EPS = 3e-16
_TINY = 1e-300


def _beta_continued_fraction(a: float, b: float, x: float) -> float:
    # The regularised incomplete beta's continued fraction, modified Lentz's method.
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        for aa in (
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ):
            d = 1.0 + aa * d
            d = 1.0 / (d if abs(d) > _TINY else _TINY)
            c = 1.0 + aa / c
            c = c if abs(c) > _TINY else _TINY
            step = d * c
            h *= step
        if abs(step - 1.0) < _EPS:
            break
    return h


def regularized_beta(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularised incomplete beta function (a, b > 0, x in [0, 1])."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _beta_continued_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _beta_continued_fraction(b, a, 1.0 - x) / b


def student_t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom."""
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    tail = 0.5 * regularized_beta(df / 2.0, 0.5, df / (df + t * t))
    return tail if t < 0 else 1.0 - tail


def student_t_quantile(p: float, df: float) -> float:
    """The t with P(T <= t) = p (bisection; p in (0, 1))."""
    lo, hi = -1e3, 1e3
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class PairedTest:
    """A one-sided paired t-test of candidate against reference on one metric."""

    n: int
    candidate_mean: float
    reference_mean: float
    mean_difference: float  # candidate - reference
    sd_difference: float
    t: float | None  # None with fewer than two pairs, or when every difference is equal
    p_worse: float  # small: the candidate is worse
    p_better: float  # small: the candidate is better

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


def paired_t_test(candidate: Sequence[float], reference: Sequence[float]) -> PairedTest:
    """Test the pairs (candidate[i], reference[i]); both sequences have the same length."""
    c = np.asarray(candidate, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if c.shape != r.shape or c.ndim != 1 or c.size == 0:
        raise ValueError(f"need two equal, non-empty 1-D samples, got {c.shape} and {r.shape}")
    d = c - r
    n = int(d.size)
    mean = float(d.mean())
    sd = float(d.std(ddof=1)) if n > 1 else 0.0
    t: float | None = None
    if n < 2:
        p_worse = p_better = 1.0  # one pair is no evidence either way
    elif sd == 0.0:
        # Every pair differs by the same amount: the sign is certain, the size exact.
        p_worse = 0.0 if mean < 0 else 1.0 if mean > 0 else 0.5
        p_better = 0.0 if mean > 0 else 1.0 if mean < 0 else 0.5
    else:
        t = mean / (sd / math.sqrt(n))
        p_worse = student_t_cdf(t, n - 1)
        p_better = 1.0 - p_worse
    return PairedTest(n, float(c.mean()), float(r.mean()), mean, sd, t, p_worse, p_better)


@dataclass(frozen=True)
class SafetyTest:
    """Exact one-sided McNemar test: does the candidate end unsafely more often?"""

    n: int
    candidate_violations: int
    reference_violations: int
    candidate_only: int  # b: the candidate violated, the reference did not
    reference_only: int  # c: the reference violated, the candidate did not
    p_worse: float  # P(X >= b), X ~ Binomial(b + c, 1/2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


def safety_test(candidate: Sequence[bool], reference: Sequence[bool]) -> SafetyTest:
    """McNemar on the pairs (candidate violated?, reference violated?)."""
    if len(candidate) != len(reference) or not candidate:
        raise ValueError("need two equal, non-empty samples of safety flags")
    b = sum(1 for x, y in zip(candidate, reference, strict=True) if x and not y)
    c = sum(1 for x, y in zip(candidate, reference, strict=True) if y and not x)
    m = b + c
    p = sum(math.comb(m, k) for k in range(b, m + 1)) / 2.0**m if m else 1.0
    return SafetyTest(len(candidate), sum(candidate), sum(reference), b, c, p)


class GateRuleError(ValueError):
    """A sequential rule with out-of-range levels, floor or looks."""


@dataclass(frozen=True)
class SequentialRule:
    """When the gate stops, fails and passes (see the module docstring)."""

    alpha: float = 0.05  # each metric's one-sided level at the last look
    interim_alpha: float = 0.001  # decisive evidence at an interim look (and "decisive")
    relative_floor: float = 0.8  # candidate mean >= floor x reference mean, at the last look
    looks: int = 3

    def __post_init__(self) -> None:
        for name in ("alpha", "interim_alpha"):
            v = getattr(self, name)
            if not (isinstance(v, float | int) and 0.0 < v < 1.0):
                raise GateRuleError(f"{name} must be in (0, 1), got {v!r}")
        if not self.interim_alpha <= self.alpha:
            raise GateRuleError("interim_alpha must not exceed alpha")
        if not (math.isfinite(self.relative_floor) and 0.0 <= self.relative_floor <= 1.0):
            raise GateRuleError(f"relative_floor must be in [0, 1], got {self.relative_floor!r}")
        if not isinstance(self.looks, int) or isinstance(self.looks, bool) or self.looks < 1:
            raise GateRuleError(f"looks must be an int >= 1, got {self.looks!r}")

    def look_sizes(self, n: int) -> list[int]:
        """Episodes flown at each look: ``looks`` near-equal groups of ``n`` (no empty one)."""
        k = min(self.looks, n)
        return sorted({round(n * (i + 1) / k) for i in range(k)})

    def floor(self, reference_mean: Any) -> Any:
        """The candidate's lowest acceptable mean on a metric (a float or an array)."""
        return self.relative_floor * reference_mean


def simulated_power(
    reference: Sequence[float],
    rule: SequentialRule,
    *,
    drop: float,
    simulations: int = 2_000,
    seed: int = 0,
) -> float:
    """Share of simulated gates whose reward check fails a candidate ``drop`` worse.

    Each simulation draws the reference's episodes and, independently, the candidate's
    from the reference's own per-episode rewards (with replacement), the candidate's
    scaled by 1 - ``drop``, and applies ``rule`` to the reward alone. Independent draws
    ignore what pairing gains, and a reward-only early pass ignores that coverage and
    safety must agree: both make the figure a lower bound for a real paired gate.
    """
    values = np.asarray(reference, dtype=np.float64)
    n = int(values.size)
    if n < 2:
        return 0.0
    rng = np.random.default_rng(seed)
    ref = rng.choice(values, size=(simulations, n), replace=True)
    cand = (1.0 - drop) * rng.choice(values, size=(simulations, n), replace=True)
    undecided = np.ones(simulations, dtype=bool)
    failed = np.zeros(simulations, dtype=bool)
    sizes = rule.look_sizes(n)
    for k, m in enumerate(sizes):
        final = k == len(sizes) - 1
        if m < 2:  # one pair decides nothing (paired_t_test's p-values are 1)
            if final:
                below = cand[:, :m].mean(axis=1) < rule.floor(ref[:, :m].mean(axis=1))
                failed |= undecided & below
            continue
        d = cand[:, :m] - ref[:, :m]
        mean = d.mean(axis=1)
        sd = d.std(axis=1, ddof=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            # Equal differences (sd 0): the sign is certain, as in paired_t_test.
            t = np.where(sd > 0, mean / (sd / math.sqrt(m)), np.sign(mean) * np.inf)
        level = rule.alpha if final else rule.interim_alpha
        worse = t <= student_t_quantile(level, m - 1)
        if final:
            below = cand[:, :m].mean(axis=1) < rule.floor(ref[:, :m].mean(axis=1))
            failed |= undecided & (worse | below)
            break
        better = t >= -student_t_quantile(rule.interim_alpha, m - 1)
        failed |= undecided & worse
        undecided &= ~(worse | better)
    return float(failed.mean())
