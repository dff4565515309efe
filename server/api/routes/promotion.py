"""Checkpoints for admins: detail with gate report and lineage, promote, roll back.

A promote or rollback changes the registry; the server's ``ActiveCheckpointWatcher``
(server.swap) then hot-swaps the new weights into every running sortie. The route pokes
it so that its own change goes out at once rather than at the next poll. Before either
commits, the target's file is loaded and hashed (``server.checkpoint_files``): a missing,
truncated or altered file is refused with a 409 and the reason, whatever the gate said,
so sorties never start from weights that cannot load.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.api.params import IdPath
from server.api.presenters import checkpoint_detail, checkpoint_public
from server.api.retrain_schemas import CheckpointDetail, PromoteIn, RollbackIn
from server.api.schemas import CheckpointPublic
from server.api.strict_json import StrictJSONRoute
from server.checkpoint_files import CheckpointFileError, load_registered
from server.deps import Admin, CheckpointWatcherDep, SessionDep, StateDep
from storage.checkpoints import (
    active_checkpoint,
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
    return checkpoint_detail(c, lineage(session, c.id), trained_on(session, c.id))


def _checkpoint(session: SessionDep, checkpoint_id: int) -> Checkpoint:
    try:
        return get_checkpoint(session, checkpoint_id)
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc


def _loadable(state: StateDep, session: SessionDep, c: Checkpoint, what: str) -> None:
    """409 unless the checkpoint loads and its bytes hash to the registry's sha256."""
    try:
        load_registered(session, c, state.store.data_dir)
    except CheckpointFileError as exc:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"{exc}; not {what}: the active checkpoint is unchanged"
        ) from exc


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
    responses={
        409: {
            "description": "Its gate failed or has not run and no reason was given, or its"
            " file does not load or hash to the registry's"
        }
    },
)
def promote_checkpoint(
    checkpoint_id: IdPath,
    body: PromoteIn,
    principal: Admin,
    session: SessionDep,
    state: StateDep,
    watcher: CheckpointWatcherDep,
) -> CheckpointDetail:
    """Make it active; 409 past a failed gate without a ``reason`` (which is audited), and
    409 when its file does not load or hash to the registry's, reason or not."""
    _loadable(state, session, _checkpoint(session, checkpoint_id), "promoted")
    try:
        promoted = promote(
            session, checkpoint_id, actor_id=principal.user_id, override_reason=body.reason
        )
    except GateNotPassedError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    except CheckpointStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    watcher.poke()  # this change goes out now, not at the watcher's next poll
    return _detail(session, promoted)


@router.post(
    "/rollback",
    response_model=CheckpointDetail,
    responses={
        404: {"description": "No such checkpoint"},
        409: {"description": "Nothing to roll back to, or that checkpoint's file does not load"},
    },
)
def rollback_checkpoint(
    body: RollbackIn,
    principal: Admin,
    session: SessionDep,
    state: StateDep,
    watcher: CheckpointWatcherDep,
) -> CheckpointDetail:
    """Re-activate ``to`` (any checkpoint that was active before) or the active one's parent;
    409 when that one's file does not load."""
    try:
        if body.to is None:
            current = active_checkpoint(session)
            if current is not None and current.parent_id is not None:
                _loadable(state, session, _checkpoint(session, current.parent_id), "rolled back to")
            restored = rollback(session, actor_id=principal.user_id)
        else:
            _loadable(state, session, _checkpoint(session, body.to), "rolled back to")
            restored = rollback_to(session, body.to, actor_id=principal.user_id)
    except CheckpointStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    watcher.poke()
    return _detail(session, restored)
