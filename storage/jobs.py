"""The retrain job queue and its state machine.

queued -> running -> succeeded | failed, and queued | running -> cancelled. Every change
is a conditional UPDATE on the expected current status, so two workers (or a worker and
an admin's cancel) can race and exactly one change wins; the loser gets a
``JobTransitionError`` naming the status it found.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from storage.errors import JobTransitionError, NotFoundError, UnknownSortieError
from storage.models import Checkpoint, JobStatus, RetrainJob, Sortie
from storage.models.base import utcnow

ALLOWED_TRANSITIONS: dict[JobStatus, frozenset[JobStatus]] = {
    JobStatus.QUEUED: frozenset({JobStatus.RUNNING, JobStatus.CANCELLED}),
    JobStatus.RUNNING: frozenset({JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED}),
    JobStatus.SUCCEEDED: frozenset(),
    JobStatus.FAILED: frozenset(),
    JobStatus.CANCELLED: frozenset(),
}


def enqueue_retrain(
    session: Session,
    *,
    method: str,
    sortie_ids: Iterable[int],
    config: dict[str, Any] | None = None,
    requested_by_id: int | None = None,
    base_checkpoint_id: int | None = None,
) -> RetrainJob:
    """Queue a retrain over these sorties."""
    ids = [int(i) for i in sortie_ids]
    if not ids:
        raise UnknownSortieError("a retrain job needs at least one sortie")
    known = set(session.scalars(select(Sortie.id).where(Sortie.id.in_(ids))))
    if missing := [i for i in ids if i not in known]:
        raise UnknownSortieError(f"sorties {missing} do not exist")
    if base_checkpoint_id is not None and session.get(Checkpoint, base_checkpoint_id) is None:
        raise NotFoundError(f"checkpoint {base_checkpoint_id} does not exist")
    job = RetrainJob(
        method=method,
        sortie_ids=ids,
        config=config or {},
        requested_by_id=requested_by_id,
        base_checkpoint_id=base_checkpoint_id,
        status=JobStatus.QUEUED,
        progress=0.0,
    )
    session.add(job)
    session.commit()
    return job


def get_job(session: Session, job_id: int) -> RetrainJob:
    """The job, freshly read, or ``NotFoundError``."""
    job = session.get(RetrainJob, job_id, populate_existing=True)
    if job is None:
        raise NotFoundError(f"retrain job {job_id} does not exist")
    return job


def list_jobs(
    session: Session, *, status: JobStatus | None = None, limit: int = 100
) -> Sequence[RetrainJob]:
    """Most recent jobs first, optionally of one status."""
    stmt = select(RetrainJob).order_by(RetrainJob.id.desc()).limit(limit)
    if status is not None:
        stmt = stmt.where(RetrainJob.status == status)
    return session.scalars(stmt).all()


def claim_next_job(session: Session, *, worker: str) -> RetrainJob | None:
    """Atomically move the oldest queued job to running for ``worker``; None if none queued.

    One UPDATE whose subquery picks the job; on PostgreSQL the subquery takes the row
    with ``FOR UPDATE SKIP LOCKED`` so concurrent workers pick different jobs instead of
    queueing behind each other. SQLite serialises writers, and the status condition in
    the UPDATE keeps a job from being claimed twice on either backend.
    """
    oldest = (
        select(RetrainJob.id)
        .where(RetrainJob.status == JobStatus.QUEUED)
        .order_by(RetrainJob.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    stmt = (
        update(RetrainJob)
        .where(RetrainJob.id == oldest, RetrainJob.status == JobStatus.QUEUED)
        .values(status=JobStatus.RUNNING, worker=worker, started_at=utcnow())
        .returning(RetrainJob.id)
    )
    job_id = session.execute(stmt).scalar()
    session.commit()
    return get_job(session, job_id) if job_id is not None else None


def report_progress(session: Session, job_id: int, progress: float) -> JobStatus:
    """Record progress in [0, 1] of a running job; returns the job's status afterwards.

    A cancelled job is not an error here: the worker sees CANCELLED and stops.
    """
    if not (math.isfinite(progress) and 0.0 <= progress <= 1.0):
        raise JobTransitionError(f"progress must be in [0, 1], got {progress}")
    session.execute(
        update(RetrainJob)
        .where(RetrainJob.id == job_id, RetrainJob.status == JobStatus.RUNNING)
        .values(progress=progress)
    )
    session.commit()
    return get_job(session, job_id).status


def succeed_job(session: Session, job_id: int, *, result_checkpoint_id: int) -> RetrainJob:
    """running -> succeeded, with the candidate checkpoint it produced."""
    if session.get(Checkpoint, result_checkpoint_id) is None:
        raise NotFoundError(f"checkpoint {result_checkpoint_id} does not exist")
    return _transition(
        session,
        job_id,
        JobStatus.SUCCEEDED,
        progress=1.0,
        result_checkpoint_id=result_checkpoint_id,
        finished_at=utcnow(),
    )


def fail_job(session: Session, job_id: int, *, error: str) -> RetrainJob:
    """running -> failed, with the reason."""
    return _transition(session, job_id, JobStatus.FAILED, error=error, finished_at=utcnow())


def cancel_job(session: Session, job_id: int) -> RetrainJob:
    """queued | running -> cancelled."""
    return _transition(session, job_id, JobStatus.CANCELLED, finished_at=utcnow())


def _transition(session: Session, job_id: int, to: JobStatus, **values: Any) -> RetrainJob:
    sources = [s for s, targets in ALLOWED_TRANSITIONS.items() if to in targets]
    result = session.execute(
        update(RetrainJob)
        .where(RetrainJob.id == job_id, RetrainJob.status.in_(sources))
        .values(status=to, **values)
        .returning(RetrainJob.id)
    )
    changed = result.scalar() is not None
    session.commit()
    job = get_job(session, job_id)
    if not changed:
        raise JobTransitionError(f"retrain job {job_id} is {job.status}; it cannot become {to}")
    return job
