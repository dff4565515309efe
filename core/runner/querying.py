"""The loop asking its overseer to demonstrate: a decider that wraps another with queries.

``QueryingDecider`` asks its ``QueryPlanner`` on every proposal. An asked step goes to
the inner decider's ``demonstrate`` (the console shows DEMONSTRATE with the proposal
hidden; the scripted overseer answers with its best motion); any other step to its
``decide``. The planner hears every settled step, so the label budget counts
interventions and answered queries alike.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from core.queries.planner import QueryPlanner
from core.queries.types import QueryAsk, QueryContext
from core.runner.interfaces import Decider, DecisionRequest
from core.runner.types import Decision, Hold


@runtime_checkable
class Demonstrator(Protocol):
    """A decider that can also be asked for the motion it would fly (a query)."""

    def decide(self, request: DecisionRequest) -> Decision | Hold: ...

    def demonstrate(self, request: DecisionRequest, ask: QueryAsk) -> Decision | Hold:
        """The overseer's motion for ``request`` with the proposal hidden: a Decision whose
        ``query`` says answered or skipped (a skipped step is then decided as usual), or a
        Hold (no answer in time, no overseer, e-stop)."""
        ...


class QueryingDecider:
    """``inner`` deciding every step, asked to demonstrate where the planner says so."""

    def __init__(self, inner: Demonstrator, planner: QueryPlanner) -> None:
        self.inner = inner
        self.planner = planner

    def decide(self, request: DecisionRequest) -> Decision | Hold:
        proposal = request.proposal
        ask = self.planner.consider(
            QueryContext(
                t=request.t, probs=proposal.probs, features=proposal.features, obs=request.obs
            )
        )
        decision = (
            self.inner.decide(request) if ask is None else self.inner.demonstrate(request, ask)
        )
        if isinstance(decision, Decision):
            self.planner.settled(intervened=decision.intervened, query=decision.query)
        return decision


def with_queries(decider: Decider, planner: QueryPlanner | None) -> Decider:
    """``decider`` asking through ``planner``; unchanged when there is none or it never asks."""
    if planner is None or planner.rule is None:
        return decider
    if not isinstance(decider, Demonstrator):
        raise TypeError(f"{type(decider).__name__} cannot be asked to demonstrate")
    return QueryingDecider(decider, planner)
