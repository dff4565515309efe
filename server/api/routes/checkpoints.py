"""Checkpoints: the registry as the console shows it (promotion lives with retraining)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status
from sqlalchemy import select

from server.api.schemas import CheckpointPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, SessionDep
from storage.checkpoints import active_checkpoint
from storage.models import Checkpoint

router = APIRouter(prefix="/checkpoints", tags=["checkpoints"], route_class=StrictJSONRoute)


def checkpoint_public(c: Checkpoint) -> CheckpointPublic:
    return CheckpointPublic(
        id=c.id,
        parent_id=c.parent_id,
        method=c.method,
        status=str(c.status),
        sha256=c.sha256,
        created_at=c.created_at,
        promoted_at=c.promoted_at,
        metrics=c.metrics or {},
        gate_passed=bool(c.gate_report["passed"]) if c.gate_report is not None else None,
    )


@router.get("", response_model=list[CheckpointPublic])
def list_checkpoints(principal: AnyRole, session: SessionDep) -> list[CheckpointPublic]:
    """Every checkpoint, newest first."""
    rows = session.scalars(select(Checkpoint).order_by(Checkpoint.id.desc())).all()
    return [checkpoint_public(c) for c in rows]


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
