"""The retrain job queue and its state machine.

queued -> running -> succeeded | failed, and queued | running -> cancelled; running ->
queued when a worker's lease ran out (its first attempt only). Every change is a
conditional UPDATE on the expected current status, so two workers (or a worker and an
admin's cancel) can race and exactly one change wins; the loser gets a
``JobTransitionError`` naming the status it found.

Leases: a claim gives the worker the job until ``lease_expires_at``; the worker renews it
with ``heartbeat``. A worker that dies (kill -9) stops renewing, and the next
``requeue_expired`` (every worker calls it before claiming) re-queues the job if it has
been tried fewer than ``MAX_ATTEMPTS`` times, else fails it with the reason. Times are the
workers' clocks (UTC): hosts sharing a database need them roughly in sync (NTP), which
a lease of tens of seconds tolerates.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from datetime import datetime, timedelta
from typing import Any, Final

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from storage.errors import JobTransitionError, NotFoundError, UnknownSortieError
from storage.models import Checkpoint, JobStatus, RetrainJob, Sortie, Step
from storage.models.base import utcnow

ALLOWED_TRANSITIONS: dict[JobStatus, frozenset[JobStatus]] = {
    JobStatus.QUEUED: frozenset({JobStatus.RUNNING, JobStatus.CANCELLED}),
    JobStatus.RUNNING: frozenset(
        {JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED, JobStatus.QUEUED}
    ),
    JobStatus.SUCCEEDED: frozenset(),
    JobStatus.FAILED: frozenset(),
    JobStatus.CANCELLED: frozenset(),
}

DEFAULT_LEASE_S: Final = 30.0
MAX_ATTEMPTS: Final = 2  # a lost lease re-queues a job once; the second loss fails it


def enqueue_retrain(
    session: Session,
    *,
    method: str,
    sortie_ids: Iterable[int],
    config: dict[str, Any] | None = None,
    requested_by_id: int | None = None,
    base_checkpoint_id: int | None = None,
    priority: int = 0,
) -> RetrainJob:
    """Queue a retrain over these sorties (higher ``priority`` is claimed first)."""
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
        priority=priority,
        attempts=0,
    )
    session.add(job)
    session.commit()
    return job


def recorded_interventions(session: Session, sortie_ids: Iterable[int]) -> int:
    """Intervened steps recorded in these sorties, as flown (before relabels): what a
    retrain of them could learn from, for deciding whether queueing one is worth it."""
    ids = [int(i) for i in sortie_ids]
    if not ids:
        return 0
    stmt = select(func.count(Step.id)).where(Step.sortie_id.in_(ids), Step.intervened.is_(True))
    return int(session.scalar(stmt) or 0)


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


def claim_next_job(
    session: Session, *, worker: str, lease_s: float = DEFAULT_LEASE_S
) -> RetrainJob | None:
    """Atomically move the next queued job to running for ``worker``; None if none queued.

    The next job is the highest priority, then the oldest. The claim counts an attempt
    and starts a lease of ``lease_s`` seconds.

    One UPDATE whose subquery picks the job; on PostgreSQL the subquery takes the row
    with ``FOR UPDATE SKIP LOCKED`` so concurrent workers pick different jobs instead of
    queueing behind each other. SQLite serialises writers, and the status condition in
    the UPDATE keeps a job from being claimed twice on either backend.
    """
    now = utcnow()
    oldest = (
        select(RetrainJob.id)
        .where(RetrainJob.status == JobStatus.QUEUED)
        .order_by(RetrainJob.priority.desc(), RetrainJob.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    stmt = (
        update(RetrainJob)
        .where(RetrainJob.id == oldest, RetrainJob.status == JobStatus.QUEUED)
        .values(
            status=JobStatus.RUNNING,
            worker=worker,
            started_at=now,
            heartbeat_at=now,
            lease_expires_at=now + timedelta(seconds=lease_s),
            attempts=RetrainJob.attempts + 1,
        )
        .returning(RetrainJob.id)
    )
    job_id = session.execute(stmt).scalar()
    session.commit()
    return get_job(session, job_id) if job_id is not None else None


def report_progress(
    session: Session, job_id: int, progress: float, *, detail: dict[str, Any] | None = None
) -> JobStatus:
    """Record progress in [0, 1] (and its ``detail``) of a running job; returns its status.

    A cancelled job is not an error here: the worker sees CANCELLED and stops.
    """
    if not (math.isfinite(progress) and 0.0 <= progress <= 1.0):
        raise JobTransitionError(f"progress must be in [0, 1], got {progress}")
    values: dict[str, Any] = {"progress": progress}
    if detail is not None:
        values["detail"] = detail
    session.execute(
        update(RetrainJob)
        .where(RetrainJob.id == job_id, RetrainJob.status == JobStatus.RUNNING)
        .values(**values)
    )
    session.commit()
    return get_job(session, job_id).status


def succeed_job(
    session: Session, job_id: int, *, result_checkpoint_id: int, worker: str | None = None
) -> RetrainJob:
    """running -> succeeded, with the candidate checkpoint it produced.

    With ``worker``, only while that worker still holds the job (its lease was not lost).
    """
    if session.get(Checkpoint, result_checkpoint_id) is None:
        raise NotFoundError(f"checkpoint {result_checkpoint_id} does not exist")
    return _transition(
        session,
        job_id,
        JobStatus.SUCCEEDED,
        worker=worker,
        progress=1.0,
        result_checkpoint_id=result_checkpoint_id,
        lease_expires_at=None,
        finished_at=utcnow(),
    )


def fail_job(session: Session, job_id: int, *, error: str, worker: str | None = None) -> RetrainJob:
    """running -> failed, with the reason (with ``worker``: only while it holds the job)."""
    return _transition(
        session,
        job_id,
        JobStatus.FAILED,
        worker=worker,
        error=error,
        lease_expires_at=None,
        finished_at=utcnow(),
    )


def heartbeat(
    session: Session, job_id: int, *, worker: str, lease_s: float = DEFAULT_LEASE_S
) -> bool:
    """Renew ``worker``'s lease on a running job; False when it no longer holds the job
    (cancelled, re-queued after a lost lease, or finished)."""
    now = utcnow()
    renewed = session.execute(
        update(RetrainJob)
        .where(
            RetrainJob.id == job_id,
            RetrainJob.status == JobStatus.RUNNING,
            RetrainJob.worker == worker,
        )
        .values(heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_s))
        .returning(RetrainJob.id)
    ).scalar()
    session.commit()
    return renewed is not None


def requeue_expired(
    session: Session, *, now: datetime | None = None, max_attempts: int = MAX_ATTEMPTS
) -> list[RetrainJob]:
    """Running jobs whose lease ran out: re-queued if tried < ``max_attempts`` times, else
    failed with the reason. Returns the jobs changed (a renewed lease wins any race)."""
    now = now or utcnow()
    expired = session.execute(
        select(RetrainJob.id, RetrainJob.worker).where(
            RetrainJob.status == JobStatus.RUNNING, RetrainJob.lease_expires_at < now
        )
    ).all()
    changed = []
    for job_id, lost_worker in expired:
        still_expired = (
            RetrainJob.id == job_id,
            RetrainJob.status == JobStatus.RUNNING,
            RetrainJob.lease_expires_at < now,
        )
        requeued = session.execute(
            update(RetrainJob)
            .where(*still_expired, RetrainJob.attempts < max_attempts)
            .values(
                status=JobStatus.QUEUED,
                worker=None,
                lease_expires_at=None,
                # Kept on the re-queued job: an admin sees why it runs a second time.
                error=f"lease of worker {lost_worker} expired; re-queued",
            )
            .returning(RetrainJob.id)
        ).scalar()
        if requeued is None:
            session.execute(
                update(RetrainJob)
                .where(*still_expired, RetrainJob.attempts >= max_attempts)
                .values(
                    status=JobStatus.FAILED,
                    lease_expires_at=None,
                    finished_at=now,
                    error=f"worker lost {max_attempts} times (lease expired); not retried",
                )
            )
        session.commit()
        job = get_job(session, job_id)
        if job.status is not JobStatus.RUNNING:
            changed.append(job)
    return changed


def cancel_job(session: Session, job_id: int) -> RetrainJob:
    """queued | running -> cancelled (a running job's worker stops at its next epoch)."""
    return _transition(
        session, job_id, JobStatus.CANCELLED, lease_expires_at=None, finished_at=utcnow()
    )


def _transition(
    session: Session, job_id: int, to: JobStatus, *, worker: str | None = None, **values: Any
) -> RetrainJob:
    # Re-queueing is requeue_expired's alone (it checks the lease); no caller asks for it.
    sources = [s for s, targets in ALLOWED_TRANSITIONS.items() if to in targets and s is not to]
    conditions = [RetrainJob.id == job_id, RetrainJob.status.in_(sources)]
    if worker is not None:
        conditions.append(RetrainJob.worker == worker)
    result = session.execute(
        update(RetrainJob).where(*conditions).values(status=to, **values).returning(RetrainJob.id)
    )
    changed = result.scalar() is not None
    session.commit()
    job = get_job(session, job_id)
    if not changed:
        if worker is not None and job.worker != worker:
            raise JobTransitionError(
                f"retrain job {job_id} is no longer held by worker {worker} ({job.status})"
            )
        raise JobTransitionError(f"retrain job {job_id} is {job.status}; it cannot become {to}")
    return job
