"""Deciders that need no person: the scripted overseer, and nobody at all.

Pilots that fly in the policy's place (the overseer alone, random, scripted) are
deciders too: ``core.runner.pilots``.
"""

from __future__ import annotations

import time

from core.overseer.scripted import ScriptedOverseer
from core.queries.types import QueryAnswer, QueryAsk, QueryResult
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, DecisionOrigin
from core.sim import RiverEnv


class ScriptedDecider:
    """The scripted overseer deciding every step (auto mode, benchmarks); never holds.

    It plans on the simulator's own state, so it only oversees simulated flights.
    """

    def __init__(self, overseer: ScriptedOverseer, env: RiverEnv) -> None:
        self.overseer = overseer
        self.env = env

    def decide(self, request: DecisionRequest) -> Decision:
        """Approve, or override with the overseer's best action and its reason."""
        started = time.monotonic()
        d = self.overseer.decide(self.env, request.proposal.action, request.history)
        return Decision(
            origin=DecisionOrigin.SCRIPTED,
            human_action=d.human_action if d.intervene else None,
            label=d.label,
            latency_ms=(time.monotonic() - started) * 1e3,
            reason=d.reason if d.intervene else None,
            detail=d,
        )

    def demonstrate(self, request: DecisionRequest, ask: QueryAsk) -> Decision:
        """Answer a query with the overseer's own best motion (it never says "can't tell")."""
        started = time.monotonic()
        best = self.overseer.best_action(self.env)
        latency = (time.monotonic() - started) * 1e3
        return Decision(
            origin=DecisionOrigin.SCRIPTED,
            human_action=best,
            latency_ms=latency,
            query=QueryResult(ask, QueryAnswer.DEMONSTRATED, latency),
        )


class Unreviewed:
    """Nobody oversees: every proposal executes as proposed (evaluation flights)."""

    def decide(self, request: DecisionRequest) -> Decision:
        """Approve."""
        return Decision(origin=DecisionOrigin.AUTO)
