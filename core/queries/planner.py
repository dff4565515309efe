"""One sortie's query planner: its rule, its label budget, its gap, its random stream."""

from __future__ import annotations

import numpy as np

from core.actions import ActionSwitches
from core.queries.rules import QueryRule, make_rule
from core.queries.types import QueryAsk, QueryContext, QueryResult, QuerySettings


class QueryPlanner:
    """Decides, step by step, whether to ask; counts the labels the sortie has.

    A label is an intervention or an answered query. Once ``labels_used`` reaches the
    budget no step is asked. A step offered again (after a hold) gets the same answer as
    the first time, so a retry never draws a second ask for one step.
    """

    def __init__(
        self,
        settings: QuerySettings,
        seed: int,
        *,
        switches: ActionSwitches | None = None,
        rule: QueryRule | None = None,
    ) -> None:
        self.settings = settings
        self.rule: QueryRule | None = (
            rule if rule is not None else make_rule(settings, switches) if settings.asks else None
        )
        self._rng = np.random.default_rng(seed)
        self.labels_used = 0
        self.asked = 0
        self.answered = 0
        self.skipped = 0
        self.interventions = 0
        self._last_query_t: int | None = None
        self._considered: tuple[int, QueryAsk | None] | None = None

    @property
    def budget_left(self) -> int:
        return max(0, self.settings.label_budget - self.labels_used)

    def consider(self, ctx: QueryContext) -> QueryAsk | None:
        """The ask for step ``ctx.t``, or None (no rule, budget spent, the rule says no)."""
        if self._considered is not None and self._considered[0] == ctx.t:
            return self._considered[1]
        ask: QueryAsk | None = None
        if self.rule is not None and self.budget_left > 0:
            ask = self.rule.consider(ctx, self._last_query_t, self._rng)
        if ask is not None:
            self._last_query_t = ctx.t
            self.asked += 1
        self._considered = (ctx.t, ask)
        return ask

    def settled(self, *, intervened: bool, query: QueryResult | None) -> None:
        """Count a decided step's labels (call once per decided step)."""
        if query is not None:
            if query.demonstrated:
                self.answered += 1
                self.labels_used += 1
            else:
                self.skipped += 1
        if intervened:
            self.interventions += 1
            self.labels_used += 1

    def counts(self) -> dict[str, int]:
        """Labels per kind, for the console's top bar and the stats."""
        return {
            "labels_used": self.labels_used,
            "label_budget": self.settings.label_budget,
            "queries_asked": self.asked,
            "queries_answered": self.answered,
            "queries_skipped": self.skipped,
            "interventions": self.interventions,
        }
