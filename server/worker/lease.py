"""The heartbeat of a running job: renews the lease from its own thread and session."""

from __future__ import annotations

import logging
import threading
from types import TracebackType

from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from storage.jobs import heartbeat

log = logging.getLogger(__name__)


class LeaseKeeper:
    """Renews ``worker``'s lease on ``job_id`` every ``interval_s`` until stopped.

    A thread of its own so that a long epoch or a long simulated evaluation never lets
    the lease run out while the worker is alive. ``lost`` is set once the job is no
    longer this worker's (cancelled, or re-queued after a lease ran out).
    """

    def __init__(
        self,
        sessions: sessionmaker[Session],
        job_id: int,
        *,
        worker: str,
        lease_s: float,
        interval_s: float,
    ) -> None:
        self._sessions, self.job_id, self.worker = sessions, job_id, worker
        self.lease_s, self.interval_s = lease_s, interval_s
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"lease-{job_id}", daemon=True)

    def __enter__(self) -> LeaseKeeper:
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        with self._sessions() as session:
            while not self._stop.wait(self.interval_s):
                try:
                    held = heartbeat(session, self.job_id, worker=self.worker, lease_s=self.lease_s)
                except SQLAlchemyError as exc:  # a database blip: retry on the next beat
                    session.rollback()
                    log.warning("heartbeat of job %s failed: %s", self.job_id, exc)
                    continue
                if not held:
                    self.lost.set()
                    return
