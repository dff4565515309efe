"""Queries: the admin's defaults for new sorties, an overseer's answer over REST, and the
labels per sortie (interventions, answered queries, skips, approvals)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status

from core.queries import QUERY_RULES, QuerySettingsError
from core.runner import DecisionConflictError
from core.runner.gate import NotAQueryError
from server.api.params import IdPath
from server.api.query_schemas import (
    AnswerIn,
    AnswerOut,
    LabelsPublic,
    QueryDefaultsIn,
    QueryDefaultsOut,
    SortieLabelsPublic,
)
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, Flier, SessionDep, StateDep
from server.query_settings import QueryDefaults
from server.sorties.answers import answer_query
from server.sorties.run import NotInControlError, SortieStateError
from storage.audit import record_audit
from storage.label_stats import sortie_labels
from storage.sorties import sortie_exists

router = APIRouter(tags=["queries"], route_class=StrictJSONRoute)
TARGET = "queries:defaults"  # the audit trail's name for the defaults


def _defaults_public(defaults: QueryDefaults) -> QueryDefaultsOut:
    return QueryDefaultsOut(
        **defaults.get().to_dict(), rules=list(QUERY_RULES), source=defaults.source
    )


@router.get("/queries/defaults", response_model=QueryDefaultsOut)
def get_defaults(principal: Flier, state: StateDep) -> QueryDefaultsOut:
    """The query settings of a sortie created without its own (the create form shows them)."""
    return _defaults_public(state.query_defaults)


@router.put("/queries/defaults", response_model=QueryDefaultsOut)
def set_defaults(
    body: QueryDefaultsIn, principal: Admin, session: SessionDep, state: StateDep
) -> QueryDefaultsOut:
    """Change the fields given; 422 with the reason when a value cannot be used."""
    changes = body.model_dump(exclude_none=True)
    if not changes:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "no setting given")
    before = state.query_defaults.get().to_dict()
    try:
        after = state.query_defaults.update(changes).to_dict()
    except QuerySettingsError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    record_audit(
        session,
        action="queries.defaults",
        actor_id=principal.user_id,
        target=TARGET,
        detail={k: {"from": before[k], "to": after[k]} for k in after if before[k] != after[k]},
    )
    return _defaults_public(state.query_defaults)


@router.post(
    "/sorties/{sortie_id}/answers",
    response_model=AnswerOut,
    responses={409: {"description": "Not the open query, not yours, or not flying here"}},
)
def answer(
    sortie_id: IdPath, body: AnswerIn, principal: Flier, session: SessionDep, state: StateDep
) -> AnswerOut:
    """Answer the open query ``t`` with a motion, or skip it; 409 when late or not yours,
    422 when the step is no query or the motion is not one the vehicle flies."""
    run = state.manager.get(sortie_id)
    if run is None:
        if not sortie_exists(session, sortie_id):
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} does not exist")
        raise HTTPException(status.HTTP_409_CONFLICT, f"sortie {sortie_id} is not flying here")
    try:
        reply = answer_query(run, principal.user_id, body.t, body.motion)
    except NotAQueryError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    except (DecisionConflictError, NotInControlError, SortieStateError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    return AnswerOut.model_validate({k: v for k, v in reply.items() if k != "type"})


@router.get("/stats/labels", response_model=LabelsPublic, tags=["retraining"])
def labels(
    principal: Admin,
    session: SessionDep,
    sorties: Annotated[int, Query(ge=1, le=500)] = 50,
) -> LabelsPublic:
    """Labels per sortie from the stored steps (the latest ``sorties``, oldest first):
    interventions, answered queries, skips and approvals (reviewed steps that flew the
    proposal), and the sortie's rule and label budget."""
    rows = sortie_labels(session, last_sorties=sorties)
    return LabelsPublic(
        sorties=[
            SortieLabelsPublic(
                sortie_id=r.sortie_id,
                started_at=r.started_at,
                ended=r.ended,
                query_rule=r.query_rule,
                label_budget=r.label_budget,
                steps=r.steps,
                reviewed_steps=r.reviewed_steps,
                labels=r.labels,
                interventions=r.interventions,
                queries_asked=r.queries_asked,
                queries_answered=r.queries_answered,
                queries_skipped=r.queries_skipped,
                approvals=r.approvals,
            )
            for r in rows
        ]
    )
