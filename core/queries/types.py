"""The records of active queries: a sortie's settings, one ask, and how it was answered."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Final

import numpy as np

# "off" asks nothing (the paper's literal protocol); the others are ``core.queries.rules``.
QUERY_RULES: Final = ("off", "Q1", "Q2", "Q3")
MAX_LABEL_BUDGET: Final = 100_000
MAX_MIN_GAP: Final = 10_000


class QuerySettingsError(ValueError):
    """Query settings that cannot be used (unknown rule, negative budget, ...)."""


@dataclass(frozen=True)
class QuerySettings:
    """How a sortie asks: its rule, its label budget and the minimum gap between queries.

    ``label_budget`` counts labels, an intervention or an answered query alike; once a
    sortie has that many, it asks no more (interventions stay possible: they are safety).
    ``min_gap`` is the fewest steps between two queries, so that answers do not bunch.
    """

    rule: str = "off"
    label_budget: int = 150
    min_gap: int = 5

    def __post_init__(self) -> None:
        rule = str(self.rule).strip()
        match = {r.lower(): r for r in QUERY_RULES}.get(rule.lower())
        if match is None:
            raise QuerySettingsError(
                f"unknown query rule {self.rule!r}; valid rules: {', '.join(QUERY_RULES)}"
            )
        object.__setattr__(self, "rule", match)
        for name, top in (("label_budget", MAX_LABEL_BUDGET), ("min_gap", MAX_MIN_GAP)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= top:
                raise QuerySettingsError(f"{name} must be an integer in [0, {top}], got {v!r}")
        if self.rule != "off" and self.min_gap < 1:
            raise QuerySettingsError("min_gap must be at least 1 when a rule asks")

    @property
    def asks(self) -> bool:
        """Whether this sortie ever asks (a rule other than off, and a budget left)."""
        return self.rule != "off" and self.label_budget > 0

    def to_dict(self) -> dict[str, Any]:
        return {"rule": self.rule, "label_budget": self.label_budget, "min_gap": self.min_gap}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> QuerySettings:
        """Settings from a JSON record (missing keys take the defaults)."""
        data = data or {}
        known = {k: data[k] for k in ("rule", "label_budget", "min_gap") if k in data}
        return cls(**known)


@dataclass(frozen=True)
class QueryContext:
    """What a rule may look at on step ``t``: the proposal's probabilities and features."""

    t: int
    probs: np.ndarray  # (4, 3) per-branch probabilities of the proposal
    features: np.ndarray | None  # (latent,) the GRU output z_t the heads read, if known
    obs: np.ndarray  # (256,) patch grid


@dataclass(frozen=True)
class QueryAsk:
    """Step ``t`` is asked: which rule asked, its score, and the inclusion probability.

    ``probability`` is the probability with which the rule includes this step (its
    design probability, before the gap and budget); the label's importance weight is
    ``1 / probability`` (``core.buffer.HitlStep.label_weight``).
    """

    t: int
    rule: str
    score: float
    probability: float

    def __post_init__(self) -> None:
        if not 0.0 < self.probability <= 1.0:
            raise QuerySettingsError(
                f"inclusion probability must be in (0, 1], got {self.probability}"
            )


class QueryAnswer(StrEnum):
    """How a query ended."""

    DEMONSTRATED = "demonstrated"  # the overseer chose the motion; it flew
    SKIPPED = "skipped"  # "can't tell": no label; the step was decided as usual


@dataclass(frozen=True)
class QueryResult:
    """An asked step's outcome, carried by its ``Decision``."""

    ask: QueryAsk
    answer: QueryAnswer
    latency_ms: float | None = None  # ask shown -> answer sent

    @property
    def demonstrated(self) -> bool:
        return self.answer is QueryAnswer.DEMONSTRATED
