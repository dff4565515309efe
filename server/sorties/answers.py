"""The controlling overseer's answer to a live sortie's query (``server.sorties.queries``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from core.actions import describe_action
from core.queries import QueryResult
from server.sorties.run import NotInControlError, SortieRun, SortieStateError


def answer_query(
    run: SortieRun,
    user_id: int,
    t: int,
    motion: Sequence[int] | None,
    *,
    received_at: float | None = None,
) -> dict[str, Any]:
    """The controlling overseer answers step ``t``'s query (``motion`` None: can't tell);
    the ``answered`` reply, with the proposal now shown. Raises as ``SortieRun.decide``
    does, and ``NotAQueryError`` for a step that is no query or a motion not flown."""
    if run.gate is None:
        raise SortieStateError(
            f"sortie {run.sortie_id} is in {run.spec.mode} mode: the scripted overseer answers"
        )
    if not run.is_controller(user_id):
        raise NotInControlError("you do not control this sortie (take control first)")
    proposal = run.loop.pending_proposal  # read first: once answered the loop moves on
    result: QueryResult = run.gate.answer(
        t, motion=motion, user_id=user_id, received_at=received_at
    )
    return {
        "type": "answered",
        "t": t,
        "answer": str(result.answer),
        "motion": list(motion) if motion is not None else None,
        "latency_ms": result.latency_ms,
        # Shown only now that the answer is in: what the policy had proposed.
        "proposed": describe_action(proposal.action) if proposal is not None else None,
    }
