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


def make_rule(settings: QuerySettings, switches: ActionSwitches | None = None) -> QueryRule:
    """A fresh rule for one sortie with ``settings`` (not "off")."""
    if settings.rule == "Q1":
        return StratifiedRandom(settings.min_gap)
    if settings.rule == "Q2":
        return EntropyProportional(settings.min_gap, switches=switches)
    raise QuerySettingsError(f"query rule {settings.rule!r} asks nothing; no rule to make")
