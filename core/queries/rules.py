"""Query rules: on which ordinary steps the drone asks its overseer to demonstrate.

A rule sees one proposal at a time (``QueryContext``) and answers with a ``QueryAsk`` or
None. Every rule works on the sortie's *stratum length* ``L = 2 g`` (``g`` the minimum
gap), so that all rules ask at the same nominal rate ``rho = 1 / L`` and differ only in
where they ask. Each keeps its own state for one sortie; a new sortie gets a new rule.
"""

from __future__ import annotations

from functools import cache
from typing import Protocol

import numpy as np

from core.actions import ActionSwitches, action_to_index, all_actions, effective_action
from core.queries.types import QueryAsk, QueryContext, QuerySettings, QuerySettingsError


class QueryRule(Protocol):
    """One sortie's rule: ask on step ``ctx.t``, or not."""

    name: str

    def consider(
        self, ctx: QueryContext, last_query_t: int | None, rng: np.random.Generator
    ) -> QueryAsk | None:
        """An ask for step ``ctx.t`` or None; never within ``min_gap`` of ``last_query_t``."""
        ...


@cache
def _motion_index(switches: ActionSwitches) -> tuple[np.ndarray, int]:
    """For each of the 81 joint actions, the index of the motion it flies; and how many."""
    motions: dict[int, int] = {}
    index = np.empty(81, dtype=np.int64)
    for a in all_actions():
        key = action_to_index(effective_action(a, switches))
        index[action_to_index(a)] = motions.setdefault(key, len(motions))
    index.setflags(write=False)
    return index, len(motions)


def motion_probabilities(probs: np.ndarray, switches: ActionSwitches) -> np.ndarray:
    """P(motion | s) for each distinct motion: the joint probabilities of the 81 actions
    (a product of the four branches) summed over the actions that fly the same motion."""
    p = np.asarray(probs, dtype=np.float64)
    joint = np.einsum("i,j,k,l->ijkl", p[0], p[1], p[2], p[3]).reshape(81)
    index, n = _motion_index(switches)
    return np.bincount(index, weights=joint, minlength=n)


def motion_entropy(probs: np.ndarray, switches: ActionSwitches | None = None) -> float:
    """H_t = -sum_m P(m|s) log P(m|s), the entropy of the motion the proposal would fly.

    Entropy over motions, not over raw branches: under ``first_branch_wins`` a confident
    first branch makes the others irrelevant, and their spread is no uncertainty.
    """
    pm = motion_probabilities(probs, switches or ActionSwitches())
    pm = pm[pm > 0]
    return float(-(pm * np.log(pm)).sum())


def _gap_ok(t: int, last_query_t: int | None, min_gap: int) -> bool:
    return last_query_t is None or t - last_query_t >= min_gap


class StratifiedRandom:
    """Q1, the control every other rule must beat: one query per stratum, at random.

    The steps are cut into strata ``[kL, (k+1)L)``, ``L = 2g``; in stratum k the rule
    draws ``u_k ~ U{0, ..., L-1}`` and asks at the first step ``t >= kL + u_k`` with
    ``t - t_prev >= g``. Inclusion probability ``p_t = 1 / L`` for every step (the gap
    only shifts an ask within its stratum, and with ``L = 2g`` it always fits).
    """

    name = "Q1"

    def __init__(self, min_gap: int) -> None:
        self.min_gap = min_gap
        self.stratum = 2 * min_gap
        self._stratum_k: int | None = None
        self._target: int | None = None  # the step this stratum asks at, None once asked

    def consider(
        self, ctx: QueryContext, last_query_t: int | None, rng: np.random.Generator
    ) -> QueryAsk | None:
        k = ctx.t // self.stratum
        if k != self._stratum_k:
            self._stratum_k = k
            self._target = k * self.stratum + int(rng.integers(self.stratum))
        if self._target is None or ctx.t < self._target:
            return None
        if not _gap_ok(ctx.t, last_query_t, self.min_gap):
            return None
        self._target = None
        return QueryAsk(t=ctx.t, rule=self.name, score=0.0, probability=1.0 / self.stratum)


class EntropyProportional:
    """Q2: ask with a probability that grows with the motion entropy, mixed with uniform.

        p_t = min(1, rho ((1 - eps) H_t / Hbar_t + eps)),   rho = 1 / (2 g),

    with ``H_t`` the motion entropy (``motion_entropy``) and ``Hbar_t`` its running mean
    over the sortie's steps so far (``H_t`` included); the step is asked with probability
    ``p_t`` if the gap allows, and ``1 / p_t`` is the label's importance weight, so that
    a learner weighting by it sees the sortie's states in their flown proportions.
    ``eps`` keeps every step's probability at least ``eps rho``: no state is unreachable.
    """

    name = "Q2"

    def __init__(self, min_gap: int, eps: float = 0.3, switches: ActionSwitches | None = None):
        if not 0.0 < eps <= 1.0:
            raise QuerySettingsError(f"eps must be in (0, 1], got {eps}")
        self.min_gap = min_gap
        self.rate = 1.0 / (2 * min_gap)
        self.eps = eps
        self.switches = switches or ActionSwitches()
        self._sum_h = 0.0
        self._n = 0

    def consider(
        self, ctx: QueryContext, last_query_t: int | None, rng: np.random.Generator
    ) -> QueryAsk | None:
        h = motion_entropy(ctx.probs, self.switches)
        self._sum_h += h
        self._n += 1
        mean_h = self._sum_h / self._n
        ratio = h / mean_h if mean_h > 0 else 1.0
        p = min(1.0, self.rate * ((1.0 - self.eps) * ratio + self.eps))
        u = float(rng.random())  # drawn on every step, so the stream does not hinge on the gap
        if u >= p or not _gap_ok(ctx.t, last_query_t, self.min_gap):
            return None
        return QueryAsk(t=ctx.t, rule=self.name, score=h, probability=p)


class UncertainNovel:
    """Q3: ask where the policy is unsure *and* few states like this one were asked.

        u_t = H_t / Hbar_t                          (motion entropy, relative to the sortie)
        k_t = sum_{j in A_t} exp(-||z_t - z_j||^2 / sigma_t^2)   (asked states near z_t)
        n_t = 1 / (1 + k_t)                          (novelty: 1 where nothing near was asked)
        s_t = u_t * n_t
        p_t = min(1, rho ((1 - eps) s_t / sbar_t + eps)),   rho = 1 / (2 g),

    with ``A_t`` the steps asked so far in the sortie, ``z`` their features (the GRU
    output the heads read), ``sigma_t^2 = kappa vbar_t`` where ``vbar_t`` is the running
    mean of ``||z_t - zbar_t||^2`` (the spread of the sortie's states, ``zbar_t`` their
    running mean; ``kappa`` = 0.1, fixed a priori), and ``sbar_t`` the running mean of
    ``s``. The step is asked with probability ``p_t`` if the gap allows, and ``1 / p_t``
    is the label's importance weight, as in Q2. The novelty factor is what Q2 lacks:
    entropy alone bunches queries into consecutive turns (issue 19: 83 % turns), whereas
    here a state near many already labelled scores low, so the queries spread over the
    sortie's states. Without features (``ctx.features`` None) it is Q2. Cost: one
    (|A|, 64) distance per step, |A| <= the label budget: microseconds.
    """

    name = "Q3"

    def __init__(
        self,
        min_gap: int,
        eps: float = 0.3,
        switches: ActionSwitches | None = None,
        kappa: float = 0.1,
    ):
        if not 0.0 < eps <= 1.0:
            raise QuerySettingsError(f"eps must be in (0, 1], got {eps}")
        self.min_gap = min_gap
        self.rate = 1.0 / (2 * min_gap)
        self.eps = eps
        self.kappa = kappa
        self.switches = switches or ActionSwitches()
        self._asked_z: np.ndarray | None = None  # (|A|, d), grown at each ask
        self._z_sum: np.ndarray | None = None
        self._sum = {"h": 0.0, "v": 0.0, "s": 0.0}
        self._n = 0

    def novelty(self, features: np.ndarray | None) -> float:
        """n_t = 1 / (1 + k_t) (the docstring's equation); 1 without features."""
        if features is None:
            return 1.0
        z = np.asarray(features, dtype=np.float64).reshape(-1)
        self._z_sum = z.copy() if self._z_sum is None else self._z_sum + z
        self._sum["v"] += float(((z - self._z_sum / self._n) ** 2).sum())
        sigma2 = self.kappa * self._sum["v"] / self._n
        if self._asked_z is None or sigma2 <= 0:
            return 1.0
        d = ((self._asked_z - z) ** 2).sum(1)
        return 1.0 / (1.0 + float(np.exp(-d / sigma2).sum()))

    def consider(
        self, ctx: QueryContext, last_query_t: int | None, rng: np.random.Generator
    ) -> QueryAsk | None:
        self._n += 1
        h = motion_entropy(ctx.probs, self.switches)
        self._sum["h"] += h
        mean_h = self._sum["h"] / self._n
        u = h / mean_h if mean_h > 0 else 1.0
        s = u * self.novelty(ctx.features)
        self._sum["s"] += s
        mean_s = self._sum["s"] / self._n
        ratio = s / mean_s if mean_s > 0 else 1.0
        p = min(1.0, self.rate * ((1.0 - self.eps) * ratio + self.eps))
        u_draw = float(rng.random())  # drawn on every step, as in Q2
        if u_draw >= p or not _gap_ok(ctx.t, last_query_t, self.min_gap):
            return None
        if ctx.features is not None:
            z = np.asarray(ctx.features, dtype=np.float64).reshape(1, -1)
            self._asked_z = z if self._asked_z is None else np.vstack([self._asked_z, z])
        return QueryAsk(t=ctx.t, rule=self.name, score=s, probability=p)


def make_rule(settings: QuerySettings, switches: ActionSwitches | None = None) -> QueryRule:
    """A fresh rule for one sortie with ``settings`` (not "off")."""
    if settings.rule == "Q1":
        return StratifiedRandom(settings.min_gap)
    if settings.rule == "Q2":
        return EntropyProportional(settings.min_gap, switches=switches)
    if settings.rule == "Q3":
        return UncertainNovel(settings.min_gap, switches=switches)
    raise QuerySettingsError(f"query rule {settings.rule!r} asks nothing; no rule to make")
