"""Checkpoints: the registry as the console shows it (promotion lives with retraining)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.api.presenters import checkpoint_public
from server.api.schemas import CheckpointPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, SessionDep
from storage.checkpoints import active_checkpoint
from storage.checkpoints import list_checkpoints as registry_newest_first

router = APIRouter(prefix="/checkpoints", tags=["checkpoints"], route_class=StrictJSONRoute)


@router.get("", response_model=list[CheckpointPublic])
def list_checkpoints(principal: AnyRole, session: SessionDep) -> list[CheckpointPublic]:
    """Every checkpoint, newest first."""
    return [checkpoint_public(c) for c in registry_newest_first(session)]


@router.get(
    "/active",
    response_model=CheckpointPublic,
    responses={404: {"description": "No checkpoint is active"}},
)
def get_active(principal: AnyRole, session: SessionDep) -> CheckpointPublic:
    """The checkpoint new sorties fly."""
    c = active_checkpoint(session)
    if c is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "no checkpoint is active")
    return checkpoint_public(c)
