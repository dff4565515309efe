"""Online mode (the paper's field protocol), opt-in per sortie.

Every ``every`` steps (default N = 10), if new interventions arrived since the last
retrain and the cumulative buffer (the sorties the active checkpoint was trained on, plus
this one) holds at least the worker's intervention floor, queue a product-default retrain
of it through the ordinary worker, promoted automatically when the **full** gate passes
it (the same gate as every admin job: paired flights with the power to see a 20 % drop;
the sortie flies on with its weights while the gate runs). At most one promotion per
``promote_every`` steps: a job triggered sooner after the last promotion's trigger is
promoted only when the gate found it decisively better. The promotion reaches this sortie
(and every other live one) through the hot-swap watcher, and new sorties start from it:
the weights carry over.

The observer runs on the loop's thread, so it only counts; queueing happens on a thread
of its own. One online job per sortie is in flight at a time: a trigger while the last
one is still queued or running waits for the next N-th step.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

from sqlalchemy.orm import Session, sessionmaker

from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS
from core.runner import LoopObserver
from core.runner.types import Execution, LoopStep
from server.worker.requests import ONLINE_PRIORITY, queue_retrain
from storage.checkpoints import active_checkpoint, trained_on
from storage.jobs import get_job, recorded_interventions
from storage.models import JobStatus

log = logging.getLogger(__name__)

DEFAULT_EVERY = 10
# At most one auto-promotion per this many steps of a sortie (unless decisive): five
# retrains' worth of new data between two weight changes the overseer has to get used to.
DEFAULT_PROMOTE_EVERY = 50

# Told of each queued online job: (job id, the step index that triggered it).
RetrainNotice = Callable[[int, int], None]


@dataclass
class OnlineRetrainer(LoopObserver):
    """A loop observer that queues online retrains of one sortie."""

    sessions: sessionmaker[Session]
    sortie_id: int
    every: int = DEFAULT_EVERY
    requested_by_id: int | None = None
    notice: RetrainNotice | None = None
    jobs: list[int] = field(default_factory=list)
    promote_every: int = DEFAULT_PROMOTE_EVERY
    # The workers' floor (WorkerSettings.min_interventions): below it a job would only
    # be refused, so none is queued.
    min_interventions: int = PRODUCT_DEFAULT_MIN_INTERVENTIONS
    # Job id -> the step that triggered it, and the trigger step of the last promoted one.
    triggered_at: dict[int, int] = field(default_factory=dict)
    last_promoted_at: int | None = None
    _since: int = 0  # interventions since the last queued retrain
    _in_flight: int | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _executor: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(max_workers=1, thread_name_prefix="online")
    )

    def __post_init__(self) -> None:
        if not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"online mode retrains every N >= 1 steps, got {self.every!r}")
        if not isinstance(self.promote_every, int) or self.promote_every < 0:
            raise ValueError(f"promote_every must be an int >= 0, got {self.promote_every!r}")

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """Count interventions; on every N-th step with new ones, queue (off this thread)."""
        with self._lock:
            self._since += int(step.decision.intervened)
            if (step.t + 1) % self.every != 0 or self._since == 0:
                return
            self._executor.submit(self._queue_logged, step.t)

    def close(self) -> None:
        """Let a queueing in progress finish; queue nothing more."""
        self._executor.shutdown(wait=True)

    def submit_now(self, t: int) -> Future[int | None]:
        """Queue a retrain at once (the bench and tests use it to time one trigger)."""
        return self._executor.submit(self._queue, t)

    def _queue_logged(self, t: int) -> int | None:
        try:
            return self._queue(t)
        except Exception:  # the sortie flies on; the next N-th step tries again
            log.exception("sortie %s: online retrain not queued at step %s", self.sortie_id, t)
            return None

    def _queue(self, t: int) -> int | None:
        with self.sessions() as session:
            if self._in_flight is not None:
                job = get_job(session, self._in_flight)
                if job.status in (JobStatus.QUEUED, JobStatus.RUNNING):
                    return None  # the next N-th step tries again
                if (job.detail or {}).get("promoted"):
                    self.last_promoted_at = self.triggered_at[job.id]
            active = active_checkpoint(session)
            cumulative = set(trained_on(session, active.id)) if active is not None else set()
            cumulative.add(self.sortie_id)
            recorded = recorded_interventions(session, cumulative)
            if recorded < self.min_interventions:  # the worker would refuse it: wait for more
                log.debug("sortie %s: %s interventions so far", self.sortie_id, recorded)
                return None
            recent = (
                self.last_promoted_at is not None and t - self.last_promoted_at < self.promote_every
            )
            job = queue_retrain(
                session,
                sortie_ids=sorted(cumulative),
                requested_by_id=self.requested_by_id,
                auto_promote=True,
                promote_only_if_decisive=recent,
                priority=ONLINE_PRIORITY,
            )
        with self._lock:
            self._since = 0
            self._in_flight = job.id
            self.triggered_at[job.id] = t
            self.jobs.append(job.id)
        log.info("sortie %s: online retrain job %s queued at step %s", self.sortie_id, job.id, t)
        if self.notice is not None:
            self.notice(job.id, t)
        return job.id
