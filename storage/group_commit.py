"""Group commit for SQLite: writes from many threads share one transaction and one commit.

SQLite has a single writer, and with ``synchronous=FULL`` each commit waits for the disk
(an fsync of the log). With several sorties recording at once, one transaction per step
makes them queue behind each other's fsyncs, and a writer that finds the lock taken
sleeps in growing steps before it looks again. Here the writes that arrive while a
commit is in flight wait for it, then go together in the next transaction: one commit
(one fsync) for all of them, each caller returning only once its own write is durable.

Each job runs alone inside the shared transaction: its exception is handed to its own
caller and the others go on. That relies on SQLite undoing a failing statement without
ending the transaction, so a job must write with one statement (it may read more).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from sqlalchemy import Connection, Engine

R = TypeVar("R")


@dataclass(eq=False)
class _Job(Generic[R]):
    work: Callable[[Connection], R]
    result: tuple[R] | None = None  # (value,) once ``work`` returned: R may be None itself
    error: BaseException | None = None
    done: bool = False


class GroupCommit:
    """Runs ``work(connection)`` jobs from any thread, committed together."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._turn = threading.Condition()
        self._queue: list[_Job[Any]] = []
        self._committing = False
        self.commits = 0  # transactions committed (fewer than jobs when they overlap)

    def run(self, work: Callable[[Connection], R]) -> R:
        """Run ``work`` in a transaction; return its result once that has committed."""
        job: _Job[R] = _Job(work)
        with self._turn:
            self._queue.append(job)
            while not job.done:
                if self._committing:  # a commit is in flight: the next one takes this job
                    self._turn.wait()
                    continue
                # Lead: commit what has queued (this job included), then wake the rest.
                batch, self._queue = self._queue, []
                self._committing = True
                self._turn.release()
                try:
                    self._commit(batch)
                finally:
                    self._turn.acquire()
                    self._committing = False
                    self._turn.notify_all()
        if job.error is not None:
            raise job.error
        assert job.result is not None  # no error: the work returned and was committed
        return job.result[0]

    def _commit(self, batch: list[_Job[Any]]) -> None:
        try:
            with self.engine.begin() as conn:
                for job in batch:
                    try:
                        job.result = (job.work(conn),)
                    except Exception as exc:  # this job's refusal; the others go on
                        job.error = exc
            self.commits += 1
        except BaseException as exc:  # the commit itself failed: nothing here is durable
            for job in batch:
                job.result, job.error = None, job.error or exc
            raise
        finally:
            for job in batch:
                job.done = True
