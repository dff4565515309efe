"""Checkpoints for admins: detail with gate report and lineage, promote, roll back.

A promote or rollback changes the registry; the server's ``ActiveCheckpointWatcher``
(server.swap) then hot-swaps the new weights into every running sortie. The route pokes
it so that its own change goes out at once rather than at the next poll.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status

from server.api.params import IdPath
from server.api.retrain_schemas import CheckpointDetail, PromoteIn, RollbackIn
from server.api.routes.checkpoints import checkpoint_public
from server.api.schemas import CheckpointPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, SessionDep
from storage.checkpoints import (
    get_checkpoint,
    lineage,
    promote,
    rollback,
    rollback_to,
    trained_on,
)
from storage.errors import CheckpointStateError, GateNotPassedError, NotFoundError
from storage.models import Checkpoint

router = APIRouter(prefix="/checkpoints", tags=["retraining"], route_class=StrictJSONRoute)


def _detail(session: SessionDep, c: Checkpoint) -> CheckpointDetail:
    report = c.gate_report
    return CheckpointDetail(
        **checkpoint_public(c).model_dump(),
        config=c.config or {},
        gate_report=report,
        lineage=[x.id for x in lineage(session, c.id)],
        trained_on=list(trained_on(session, c.id)),
    )


def _checkpoint(session: SessionDep, checkpoint_id: int) -> Checkpoint:
    try:
        return get_checkpoint(session, checkpoint_id)
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc


def _poke_hot_swap(request: Request) -> None:
    watcher = getattr(request.app.state, "checkpoint_watcher", None)
    if watcher is not None:
        watcher.poke()


@router.get("/{checkpoint_id:int}", response_model=CheckpointDetail)
def checkpoint(checkpoint_id: IdPath, principal: Admin, session: SessionDep) -> CheckpointDetail:
    """One checkpoint with its config, gate report, lineage and training sorties."""
    return _detail(session, _checkpoint(session, checkpoint_id))


@router.get("/{checkpoint_id:int}/gate")
def gate_report(checkpoint_id: IdPath, principal: Admin, session: SessionDep) -> dict[str, object]:
    """The validation gate's report (404 while the gate has not run)."""
    report = _checkpoint(session, checkpoint_id).gate_report
    if report is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"checkpoint {checkpoint_id} has no gate report"
        )
    return report


@router.get("/{checkpoint_id:int}/lineage", response_model=list[CheckpointPublic])
def checkpoint_lineage(
    checkpoint_id: IdPath, principal: Admin, session: SessionDep
) -> list[CheckpointPublic]:
    """The chain of parents, root first, ending with this checkpoint."""
    _checkpoint(session, checkpoint_id)
    return [checkpoint_public(c) for c in lineage(session, checkpoint_id)]


@router.post(
    "/{checkpoint_id:int}/promote",
    response_model=CheckpointDetail,
    responses={409: {"description": "Its gate failed or has not run, and no reason was given"}},
)
def promote_checkpoint(
    checkpoint_id: IdPath,
    body: PromoteIn,
    principal: Admin,
    session: SessionDep,
    request: Request,
) -> CheckpointDetail:
    """Make it active; 409 past a failed gate without a ``reason`` (which is audited)."""
    _checkpoint(session, checkpoint_id)
    try:
        promoted = promote(
            session, checkpoint_id, actor_id=principal.user_id, override_reason=body.reason
        )
    except GateNotPassedError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    except CheckpointStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    _poke_hot_swap(request)
    return _detail(session, promoted)


@router.post(
    "/rollback",
    response_model=CheckpointDetail,
    responses={
        404: {"description": "No such checkpoint"},
        409: {"description": "Nothing to roll back to"},
    },
)
def rollback_checkpoint(
    body: RollbackIn, principal: Admin, session: SessionDep, request: Request
) -> CheckpointDetail:
    """Re-activate ``to`` (any checkpoint that was active before) or the active one's parent."""
    try:
        if body.to is None:
            restored = rollback(session, actor_id=principal.user_id)
        else:
            _checkpoint(session, body.to)
            restored = rollback_to(session, body.to, actor_id=principal.user_id)
    except CheckpointStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    _poke_hot_swap(request)
    return _detail(session, restored)
