"""The planner: label budget, retries, counts."""

from __future__ import annotations

import numpy as np

from core.queries import (
    QueryAnswer,
    QueryContext,
    QueryPlanner,
    QueryResult,
    QuerySettings,
)


def ctx(t: int) -> QueryContext:
    return QueryContext(t=t, probs=np.full((4, 3), 1 / 3), features=None, obs=np.zeros(256))


def test_the_budget_counts_interventions_and_answers_and_then_stops_asking() -> None:
    planner = QueryPlanner(QuerySettings(rule="Q1", label_budget=6, min_gap=2), seed=0)
    asked = []
    for t in range(200):
        ask = planner.consider(ctx(t))
        if ask is not None:
            asked.append(t)
            planner.settled(intervened=False, query=QueryResult(ask, QueryAnswer.DEMONSTRATED))
        else:
            planner.settled(intervened=t == 1, query=None)
    assert planner.labels_used == 6
    assert planner.interventions == 1 and planner.answered == 5 == len(asked)
    assert planner.budget_left == 0


def test_a_skip_is_no_label_and_a_retried_step_is_not_asked_twice() -> None:
    planner = QueryPlanner(QuerySettings(rule="Q1", label_budget=10, min_gap=1), seed=3)
    t = next(t for t in range(100) if planner.consider(ctx(t)) is not None)
    again = planner.consider(ctx(t))
    assert again is not None and again.t == t and planner.asked == 1
    planner.settled(intervened=False, query=QueryResult(again, QueryAnswer.SKIPPED))
    assert planner.labels_used == 0 and planner.skipped == 1


def test_off_never_asks() -> None:
    planner = QueryPlanner(QuerySettings(), seed=0)
    assert planner.rule is None
    assert all(planner.consider(ctx(t)) is None for t in range(50))
