"""Relabelling a recorded decision (annotator, admin): a new revision, never an edit."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy.orm import Session

from server.api.params import IdPath
from server.api.presenters import revisions_public
from server.api.schemas import RelabelIn, RevisionPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, Labeller, SessionDep
from storage.accounts import usernames
from storage.errors import AuthError, InvalidRecordError, MissingStepError
from storage.models import Step
from storage.relabels import decision_history, relabel_step

router = APIRouter(prefix="/steps", tags=["relabels"], route_class=StrictJSONRoute)


def _history(session: Session, step_id: int) -> list[RevisionPublic]:
    """A step's decision history for the API: revision 0 (as recorded), then relabels."""
    return revisions_public(decision_history(session, step_id), usernames(session))


@router.post(
    "/{step_id}/relabels", response_model=RevisionPublic, status_code=status.HTTP_201_CREATED
)
def relabel(
    step_id: IdPath, body: RelabelIn, principal: Labeller, session: SessionDep
) -> RevisionPublic:
    """Append a revision of step ``step_id``'s decision (the original stays)."""
    if body.intervened and body.human_action is None:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, "an override (intervened) needs its human_action"
        )
    # On a step asked as a query the motion is kept without an override: the demonstration
    # as revised (storage.dataset.is_demonstration); elsewhere an approval has no motion.
    step = session.get(Step, step_id)
    asked = step is not None and step.query_rule is not None
    try:
        row = relabel_step(
            session,
            step_id=step_id,
            author_id=principal.user_id,
            reason=body.reason,
            human_action=tuple(body.human_action)
            if (body.intervened or asked) and body.human_action
            else None,
            intervened=body.intervened,
            label=body.label,
            excluded=body.excluded,
        )
    except MissingStepError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
    except AuthError as exc:
        raise HTTPException(status.HTTP_403_FORBIDDEN, str(exc)) from exc
    except InvalidRecordError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    return next(r for r in _history(session, step_id) if r.revision == row.revision)


@router.get("/{step_id}/relabels", response_model=list[RevisionPublic])
def history(step_id: IdPath, principal: AnyRole, session: SessionDep) -> list[RevisionPublic]:
    """Revision 0 (as recorded) and every relabel, oldest first."""
    try:
        return _history(session, step_id)
    except MissingStepError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
