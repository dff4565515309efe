"""The worker loop: re-queue jobs whose worker died, claim the next one, run it, repeat.

Several workers may share one PostgreSQL store, on this host or others: the claim takes
its row with ``FOR UPDATE SKIP LOCKED`` and a conditional UPDATE, so a job runs once.
SQLite serialises writers; run one worker there. Retraining uses one torch thread, so a
worker never starves a step loop on the same machine (bench/retrain.py).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from dataclasses import dataclass
from pathlib import Path

import torch
from sqlalchemy import Engine
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from core.learn.gate_settings import FULL_GATE, GateSettings
from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS
from server.worker.job_runner import JobOutcome, JobRunner
from server.worker.lease import LeaseKeeper
from storage.db import make_sessionmaker
from storage.jobs import DEFAULT_LEASE_S, claim_next_job, requeue_expired

log = logging.getLogger(__name__)

# Idle wait between two looks at an empty queue. An online retrain waits for it before
# anything starts; a look is one indexed SELECT ... SKIP LOCKED, cheap at 20 per second.
DEFAULT_POLL_S = 0.05


def default_worker_name() -> str:
    """host:pid, unique among the workers of one store."""
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class WorkerSettings:
    """Timing of the loop and the gate's size."""

    name: str
    lease_s: float = DEFAULT_LEASE_S
    heartbeat_s: float = DEFAULT_LEASE_S / 6
    poll_s: float = DEFAULT_POLL_S
    gate: GateSettings = FULL_GATE  # every job's, online ones included
    # The fewest usable interventions a job retrains on (core.learn.data_floor).
    min_interventions: int = PRODUCT_DEFAULT_MIN_INTERVENTIONS

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a worker needs a name")
        if not 0 < self.heartbeat_s < self.lease_s:
            raise ValueError(
                f"heartbeat ({self.heartbeat_s} s) must be positive and shorter than the"
                f" lease ({self.lease_s} s)"
            )
        if self.poll_s <= 0:
            raise ValueError(f"poll interval must be > 0, got {self.poll_s}")
        if self.min_interventions < 0:
            raise ValueError(f"min_interventions must be >= 0, got {self.min_interventions}")


def warm_up() -> None:
    """Pay torch's one-time costs before the first job, not inside it.

    The first optimiser built in a process imports torch's compiler stack (seconds on a
    busy machine): an online retrain must not wait for that.
    """
    param = torch.nn.Parameter(torch.zeros(1))
    torch.optim.Adam([param], lr=1e-3).step()


class Worker:
    """Runs jobs one at a time until ``stop()`` (which lets the current job finish)."""

    def __init__(self, engine: Engine, data_dir: Path, settings: WorkerSettings) -> None:
        self.settings = settings
        self.sessions: sessionmaker[Session] = make_sessionmaker(engine)
        self.runner = JobRunner(
            self.sessions,
            data_dir,
            settings.name,
            gate=settings.gate,
            min_interventions=settings.min_interventions,
        )
        self._stop = threading.Event()
        self.ready = threading.Event()  # set once warmed up, just before the first claim
        self.outcomes: list[tuple[int, JobOutcome]] = []

    def stop(self) -> None:
        """Ask the loop to end after the job in hand (from a signal handler or a thread)."""
        self._stop.set()

    def run(self, *, max_jobs: int | None = None, exit_when_idle: bool = False) -> int:
        """Loop until stopped (or ``max_jobs`` ran, or the queue is empty with
        ``exit_when_idle``); returns the number of jobs run."""
        torch.set_num_threads(1)
        warm_up()
        self.runner.prepare()
        self.ready.set()
        done = 0
        while not self._stop.is_set() and (max_jobs is None or done < max_jobs):
            job_id = self._next_job()
            if job_id is None:
                if exit_when_idle:
                    break
                self._stop.wait(self.settings.poll_s)
                continue
            outcome = self.run_claimed(job_id)
            self.outcomes.append((job_id, outcome))
            log.info("job %s: %s", job_id, outcome)
            done += 1
        return done

    def run_claimed(self, job_id: int) -> JobOutcome:
        """Run a job this worker has claimed, its lease kept alive meanwhile."""
        s = self.settings
        with LeaseKeeper(
            self.sessions, job_id, worker=s.name, lease_s=s.lease_s, interval_s=s.heartbeat_s
        ) as lease:
            return self.runner.run(job_id, cancelled=lease.lost)

    def _next_job(self) -> int | None:
        with self.sessions() as session:
            try:
                for job in requeue_expired(session):
                    log.warning("job %s: lease expired -> %s (%s)", job.id, job.status, job.error)
                s = self.settings
                claimed = claim_next_job(session, worker=s.name, lease_s=s.lease_s)
            except OperationalError as exc:  # database away for a moment: try again later
                session.rollback()
                log.warning("cannot reach the queue: %s", exc.orig)
                return None
            return claimed.id if claimed is not None else None
