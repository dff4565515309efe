"""Relabelling a recorded decision (annotator, admin): a new revision, never an edit."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.api.params import IdPath
from server.api.schemas import RelabelIn, RevisionPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, Labeller, SessionDep
from storage.errors import AuthError, InvalidRecordError, MissingStepError
from storage.models import User
from storage.relabels import decision_history, relabel_step

router = APIRouter(prefix="/steps", tags=["relabels"], route_class=StrictJSONRoute)


def revisions_public(
    session: Session, step_id: int, names: dict[int, str] | None = None
) -> list[RevisionPublic]:
    """A step's decision history for the API: revision 0 (as recorded), then relabels."""
    if names is None:
        names = {u.id: u.username for u in session.scalars(select(User))}
    return [
        RevisionPublic(
            revision=r.revision,
            author=names.get(r.author_id) if r.author_id else None,
            created_at=r.created_at,
            reason=r.reason,
            human_action=list(r.decision.human_action) if r.decision.human_action else None,
            intervened=r.decision.intervened,
            label=r.decision.label,
            excluded=r.decision.excluded,
        )
        for r in decision_history(session, step_id)
    ]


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
    try:
        row = relabel_step(
            session,
            step_id=step_id,
            author_id=principal.user_id,
            reason=body.reason,
            human_action=tuple(body.human_action)
            if body.intervened and body.human_action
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
    return next(r for r in revisions_public(session, step_id) if r.revision == row.revision)


@router.get("/{step_id}/relabels", response_model=list[RevisionPublic])
def history(step_id: IdPath, principal: AnyRole, session: SessionDep) -> list[RevisionPublic]:
    """Revision 0 (as recorded) and every relabel, oldest first."""
    try:
        return revisions_public(session, step_id)
    except MissingStepError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
