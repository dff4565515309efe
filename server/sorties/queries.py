"""A live sortie's queries: its planner, its rig asking through it, the ``query`` message
its viewers get (the overseer's answers: ``server.sorties.answers``).

A sortie with a rule other than ``off`` asks through ``core.runner.querying``: its rig's
decider (the gate, a MAVLink vehicle's failsafe guard around the gate, or the scripted
overseer) is wrapped with the sortie's ``QueryPlanner``, seeded with the sortie's id, so
a sortie's asks are reproducible from its config. An asked step is shown as a ``query``
(the motions the vehicle flies, never the proposal: no anchoring) until it is answered.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from core.actions import Action, ActionSwitches, describe_action
from core.queries import QueryPlanner, QuerySettings
from core.runner.gate import OpenStep
from core.runner.querying import with_queries
from core.runner.rigs import Rig


def query_planner(
    settings: QuerySettings, sortie_id: int, switches: ActionSwitches
) -> QueryPlanner | None:
    """The sortie's planner, or None when it asks nothing (rule off, no budget)."""
    if not settings.asks:
        return None
    return QueryPlanner(settings, seed=sortie_id, switches=switches)


def asking(rig: Rig, planner: QueryPlanner | None) -> Rig:
    """``rig`` whose decider asks through ``planner`` (unchanged without one)."""
    if planner is None:
        return rig
    return replace(rig, decider=with_queries(rig.decider, planner))


def motion_choices(motions: Sequence[Action]) -> list[dict[str, Any]]:
    """The motions a query offers, as the page lists them (action and its name)."""
    return [{"action": list(m), "describe": describe_action(m)} for m in motions]


def query_message(open_step: OpenStep, labels: dict[str, int] | None) -> dict[str, Any]:
    """The ``query`` WebSocket message of an open query: no proposal in it."""
    assert open_step.query is not None
    return {
        "type": "query",
        "t": open_step.t,
        "kind": "demonstrate",
        "rule": open_step.query.rule,
        "motions": motion_choices(open_step.motions),
        "mode": str(open_step.mode),
        "timeout_ms": round((open_step.decision_deadline - open_step.offered_at) * 1e3),
        "labels": labels,
    }
