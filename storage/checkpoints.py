"""The checkpoint registry: candidates, one active checkpoint, retirement, rollback, lineage.

Statuses: a retrain registers a *candidate*; ``promote`` makes it *active* and retires
the previous active one; ``rollback`` retires the active one and re-activates its
parent (the checkpoint it was retrained from), ``rollback_to`` any checkpoint that was
active before. The database holds at most one active row (partial unique index), so two
concurrent promotes cannot both win.

The validation gate: a retrained checkpoint that never flew (it has a parent and was
never active) is promoted only when its stored gate report passed, or with a written
``override_reason``, which is audited with the failures it overrode.

The bytes: ``register_candidate(data=...)`` stores them with the row (checked against its
sha256, ``storage.checkpoint_blobs``); ``path=`` registers a file only the registry's
tests and pre-0008 rows use.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.audit import record_audit
from storage.checkpoint_blobs import CorruptCheckpointError, check_bytes, put_checkpoint_bytes
from storage.errors import (
    CheckpointStateError,
    DeletionRefusedError,
    GateNotPassedError,
    InvalidRecordError,
    NotFoundError,
    UnknownSortieError,
)
from storage.models import (
    Checkpoint,
    CheckpointBlob,
    CheckpointSortie,
    CheckpointStatus,
    RetrainJob,
    Sortie,
)
from storage.models.base import utcnow

_SHA256 = re.compile(r"^[0-9a-f]{64}$")


def register_candidate(
    session: Session,
    *,
    method: str,
    config: dict[str, Any],
    sha256: str,
    data: bytes | None = None,
    path: str = "",
    metrics: dict[str, Any] | None = None,
    parent_id: int | None = None,
    trained_on: Iterable[int] = (),
    actor_id: int | None = None,
) -> Checkpoint:
    """Record a new candidate checkpoint, its bytes and the sorties it was trained on.

    ``data`` (the sealed checkpoint, ``core.model.checkpoint.checkpoint_bytes``) is refused
    (``InvalidRecordError``) unless it hashes to ``sha256``; it is committed with the row.
    """
    if not _SHA256.match(sha256):
        raise InvalidRecordError(f"sha256 must be 64 lowercase hex digits, got {sha256!r}")
    if (data is None) == (not path):
        raise InvalidRecordError("a checkpoint is registered with its bytes (or a file path)")
    if data is not None:
        try:
            check_bytes(data, sha256, "the checkpoint's bytes")
        except CorruptCheckpointError as exc:
            raise InvalidRecordError(str(exc)) from exc
    if parent_id is not None and session.get(Checkpoint, parent_id) is None:
        raise NotFoundError(f"parent checkpoint {parent_id} does not exist")
    sortie_ids = sorted(set(int(i) for i in trained_on))
    known = set(session.scalars(select(Sortie.id).where(Sortie.id.in_(sortie_ids))))
    if missing := [i for i in sortie_ids if i not in known]:
        raise UnknownSortieError(f"sorties {missing} do not exist")
    checkpoint = Checkpoint(
        method=method,
        config=config,
        sha256=sha256,
        path=path,
        metrics=metrics or {},
        parent_id=parent_id,
        status=CheckpointStatus.CANDIDATE,
    )
    session.add(checkpoint)
    try:
        session.flush()
        session.add_all(
            CheckpointSortie(checkpoint_id=checkpoint.id, sortie_id=i) for i in sortie_ids
        )
        if data is not None:
            put_checkpoint_bytes(session, checkpoint, data)
        record_audit(
            session,
            action="checkpoint.register",
            actor_id=actor_id,
            target=f"checkpoint:{checkpoint.id}",
            detail={"method": method, "sha256": sha256, "trained_on": sortie_ids},
        )  # commits the checkpoint, its sorties and the audit row together
    except IntegrityError as exc:
        session.rollback()
        raise InvalidRecordError(f"checkpoint refused: {exc.orig}") from exc
    return checkpoint


def job_candidates(session: Session, job_id: int) -> Sequence[Checkpoint]:
    """The checkpoints retrain job ``job_id`` registered (its ``config.job_id``), oldest first.

    More than one attempt of a job can reach the registry (a worker killed after
    registering its candidate, the job re-queued): the next attempt finds them here.
    """
    stmt = (
        select(Checkpoint)
        .where(Checkpoint.config["job_id"].as_integer() == int(job_id))
        .order_by(Checkpoint.id)
    )
    return session.scalars(stmt).all()


def discard_candidate(
    session: Session, checkpoint_id: int, *, reason: str, actor_id: int | None = None
) -> None:
    """Delete a candidate that never flew (no promotion, no child, no job result), audited.

    How a retried job replaces the unusable candidate of an earlier attempt; anything that
    was active, has descendants or is a job's result is refused (``DeletionRefusedError``).
    """
    checkpoint = get_checkpoint(session, checkpoint_id)
    if checkpoint.status is not CheckpointStatus.CANDIDATE or checkpoint.promoted_at is not None:
        raise DeletionRefusedError(f"checkpoint {checkpoint_id} has been active: it stays")
    dependants = [
        session.scalar(select(Checkpoint.id).where(Checkpoint.parent_id == checkpoint_id)),
        session.scalar(
            select(RetrainJob.id).where(
                (RetrainJob.result_checkpoint_id == checkpoint_id)
                | (RetrainJob.base_checkpoint_id == checkpoint_id)
            )
        ),
        session.scalar(select(Sortie.id).where(Sortie.start_checkpoint_id == checkpoint_id)),
    ]
    if any(d is not None for d in dependants):
        raise DeletionRefusedError(
            f"checkpoint {checkpoint_id} is a parent, a job's result or a sortie's start: it stays"
        )
    try:
        session.execute(
            delete(CheckpointSortie).where(CheckpointSortie.checkpoint_id == checkpoint_id)
        )
        session.execute(delete(CheckpointBlob).where(CheckpointBlob.checkpoint_id == checkpoint_id))
        session.execute(delete(Checkpoint).where(Checkpoint.id == checkpoint_id))
        record_audit(
            session,
            action="checkpoint.discard",
            actor_id=actor_id,
            target=f"checkpoint:{checkpoint_id}",
            detail={"reason": reason, "sha256": checkpoint.sha256, "path": checkpoint.path},
        )  # commits the deletion with its audit row
    except IntegrityError as exc:
        session.rollback()
        raise DeletionRefusedError(f"checkpoint {checkpoint_id} not discarded: {exc.orig}") from exc
    session.expunge(checkpoint)


def get_checkpoint(session: Session, checkpoint_id: int) -> Checkpoint:
    """The checkpoint, or ``NotFoundError``."""
    checkpoint = session.get(Checkpoint, checkpoint_id)
    if checkpoint is None:
        raise NotFoundError(f"checkpoint {checkpoint_id} does not exist")
    return checkpoint


def list_checkpoints(session: Session) -> Sequence[Checkpoint]:
    """Every checkpoint, newest first."""
    return session.scalars(select(Checkpoint).order_by(Checkpoint.id.desc())).all()


def has_checkpoints(session: Session) -> bool:
    """Whether the registry holds any checkpoint (a new store has none until the novice)."""
    return bool(session.scalar(select(func.count()).select_from(Checkpoint)))


def reload_checkpoint(session: Session, checkpoint: Checkpoint) -> Checkpoint:
    """``checkpoint`` with its columns read again from the store (another process, e.g. a
    promotion that committed on a retry, may have changed it since it was loaded)."""
    session.refresh(checkpoint)
    return checkpoint


def active_checkpoint(session: Session) -> Checkpoint | None:
    """The checkpoint the runner should fly, if any."""
    stmt = select(Checkpoint).where(Checkpoint.status == CheckpointStatus.ACTIVE)
    return session.scalar(stmt)


def set_gate_report(session: Session, checkpoint_id: int, report: dict[str, Any]) -> Checkpoint:
    """Store the validation gate's report (a dict with a boolean ``passed``) with a checkpoint."""
    if not isinstance(report.get("passed"), bool):
        raise InvalidRecordError("a gate report needs a boolean 'passed'")
    checkpoint = get_checkpoint(session, checkpoint_id)
    checkpoint.gate_report = report
    session.commit()
    return checkpoint


def gate_blocker(checkpoint: Checkpoint) -> str | None:
    """Why the gate keeps this checkpoint from being promoted; None if nothing does."""
    if checkpoint.parent_id is None or checkpoint.promoted_at is not None:
        return None  # a root (the shipped novice, an import) or one that has flown before
    report = checkpoint.gate_report
    if report is None:
        return f"checkpoint {checkpoint.id} has no validation gate report yet"
    if not report.get("passed"):
        failures = "; ".join(str(f) for f in report.get("failures", [])) or "no reason recorded"
        return f"checkpoint {checkpoint.id} failed the validation gate: {failures}"
    return None


def promote(
    session: Session,
    checkpoint_id: int,
    *,
    actor_id: int | None = None,
    override_reason: str | None = None,
) -> Checkpoint:
    """Make a checkpoint active, retiring the one that was active.

    Refused (``GateNotPassedError``) for a candidate the gate has not passed, unless an
    ``override_reason`` is written; the override is audited with what it overrode.
    """
    checkpoint = get_checkpoint(session, checkpoint_id)
    if checkpoint.status is CheckpointStatus.ACTIVE:
        raise CheckpointStateError(f"checkpoint {checkpoint_id} is already active")
    blocker = gate_blocker(checkpoint)
    reason = (override_reason or "").strip()
    if blocker is not None and not reason:
        raise GateNotPassedError(f"{blocker}; promoting it anyway needs a written reason")
    previous = active_checkpoint(session)
    try:
        if blocker is not None:
            record_audit(
                session,
                action="checkpoint.promote_override",
                actor_id=actor_id,
                target=f"checkpoint:{checkpoint_id}",
                detail={"reason": reason, "overrode": blocker},
                commit=False,
            )
        if previous is not None:
            session.execute(
                update(Checkpoint)
                .where(Checkpoint.id == previous.id)
                .values(status=CheckpointStatus.RETIRED)
            )
        session.execute(
            update(Checkpoint)
            .where(Checkpoint.id == checkpoint_id)
            .values(status=CheckpointStatus.ACTIVE, promoted_at=utcnow())
        )
        record_audit(
            session,
            action="checkpoint.promote",
            actor_id=actor_id,
            target=f"checkpoint:{checkpoint_id}",
            detail={"retired": previous.id if previous is not None else None},
        )  # commits both status changes and the audit row together
    except IntegrityError as exc:
        session.rollback()
        raise CheckpointStateError(
            f"checkpoint {checkpoint_id} not promoted: another promotion won the race"
        ) from exc
    session.refresh(checkpoint)
    return checkpoint


def rollback(session: Session, *, actor_id: int | None = None) -> Checkpoint:
    """Retire the active checkpoint and re-activate its parent (repeat to walk further up)."""
    current = active_checkpoint(session)
    if current is None:
        raise CheckpointStateError("no active checkpoint to roll back")
    if current.parent_id is None:
        raise CheckpointStateError(
            f"checkpoint {current.id} has no parent: nothing to roll back to"
        )
    restored = promote(session, current.parent_id, actor_id=actor_id)
    record_audit(
        session, action="checkpoint.rollback", actor_id=actor_id, target=f"checkpoint:{current.id}"
    )
    return restored


def rollback_to(session: Session, checkpoint_id: int, *, actor_id: int | None = None) -> Checkpoint:
    """Re-activate a checkpoint that was active before (any earlier one, not only the parent)."""
    target = get_checkpoint(session, checkpoint_id)
    if target.status is CheckpointStatus.ACTIVE:
        raise CheckpointStateError(f"checkpoint {checkpoint_id} is already active")
    if target.promoted_at is None and target.parent_id is not None:
        raise CheckpointStateError(
            f"checkpoint {checkpoint_id} was never active: promote it instead (the gate applies)"
        )
    current = active_checkpoint(session)
    restored = promote(session, checkpoint_id, actor_id=actor_id)
    record_audit(
        session,
        action="checkpoint.rollback",
        actor_id=actor_id,
        target=f"checkpoint:{current.id if current is not None else None}",
        detail={"to": checkpoint_id},
    )
    return restored


def retire(session: Session, checkpoint_id: int, *, actor_id: int | None = None) -> Checkpoint:
    """Retire a candidate (rejected by validation) or the active checkpoint."""
    checkpoint = get_checkpoint(session, checkpoint_id)
    if checkpoint.status is CheckpointStatus.RETIRED:
        raise CheckpointStateError(f"checkpoint {checkpoint_id} is already retired")
    checkpoint.status = CheckpointStatus.RETIRED
    record_audit(
        session,
        action="checkpoint.retire",
        actor_id=actor_id,
        target=f"checkpoint:{checkpoint_id}",
    )  # commits the status change with its audit row
    return checkpoint


def lineage(session: Session, checkpoint_id: int) -> list[Checkpoint]:
    """The chain of parents, root first, ending with this checkpoint."""
    chain: list[Checkpoint] = []
    seen: set[int] = set()
    node: Checkpoint | None = get_checkpoint(session, checkpoint_id)
    while node is not None and node.id not in seen:
        seen.add(node.id)
        chain.append(node)
        node = session.get(Checkpoint, node.parent_id) if node.parent_id is not None else None
    return list(reversed(chain))


def trained_on(session: Session, checkpoint_id: int) -> Sequence[int]:
    """The sorties a checkpoint was trained on."""
    get_checkpoint(session, checkpoint_id)
    stmt = (
        select(CheckpointSortie.sortie_id)
        .where(CheckpointSortie.checkpoint_id == checkpoint_id)
        .order_by(CheckpointSortie.sortie_id)
    )
    return session.scalars(stmt).all()
