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

Given the sortie's ``slot`` and the store's ``data_dir``, the same trigger also runs the
**fast path** (``server.online_fast``): an in-process retrain of the cumulative buffer from a
warm cache, a cheap check of the candidate (finite, bounded divergence, labels not
unlearned, a short paired safety screen) and a swap into this sortie only, seconds after the
trigger; the full gate above still decides promotion to the fleet and new sorties.

The observer runs on the loop's thread, so it only counts (and hands the step to the fast
path, an append); queueing and the fast path each run on a thread of their own. One online
job per sortie is in flight at a time, and one fast update: a trigger while the last one is
still queued, running or updating waits for the next N-th step.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import torch
from sqlalchemy.orm import Session, sessionmaker

from core.learn.gate_fast import FAST_CHECK, FastCheckSettings
from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS
from core.runner import LoopObserver, PolicySlot
from core.runner.types import Execution, LoopStep
from server.online_fast import FastUpdate, Learner, SortieFastPath, product_default_learner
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
# Told of each fast update when it is done (admitted and offered, refused or skipped).
FastNotice = Callable[[FastUpdate], None]


def _one_torch_thread() -> None:
    torch.set_num_threads(1)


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
    # The fast path runs when both are given: the sortie's slot and the store's data dir.
    slot: PolicySlot | None = None
    data_dir: Path | None = None
    fast_settings: FastCheckSettings = FAST_CHECK
    fast_learner: Learner = product_default_learner
    fast_notice: FastNotice | None = None
    queue_jobs: bool = True  # the worker path (False: the fast path alone, for the bench)
    fast: SortieFastPath | None = None
    _since: int = 0  # labels since the last queued retrain
    _fast_since: int = 0  # labels since the last fast update
    _fast_busy: bool = False
    _in_flight: int | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _executor: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(max_workers=1, thread_name_prefix="online")
    )
    # One torch thread for the fast path's retrains, as ``spar worker`` runs them (a second
    # intra-op thread only slows them on shared cores); OpenMP's setting is per thread, so
    # the loop's own thread keeps its own.
    _fast_executor: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="online-fast", initializer=_one_torch_thread
        )
    )

    def __post_init__(self) -> None:
        if not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"online mode retrains every N >= 1 steps, got {self.every!r}")
        if not isinstance(self.promote_every, int) or self.promote_every < 0:
            raise ValueError(f"promote_every must be an int >= 0, got {self.promote_every!r}")
        if self.fast is None and self.slot is not None and self.data_dir is not None:
            self.fast = SortieFastPath(
                self.sessions,
                self.sortie_id,
                self.slot,
                self.data_dir,
                settings=self.fast_settings,
                min_labels=self.min_interventions,
                learner=self.fast_learner,
                requested_by_id=self.requested_by_id,
            )
        if self.fast is not None:  # the cache and the parent's screen, before a trigger
            self._fast_busy = True
            self._fast_executor.submit(self._fast_logged, None)

    @property
    def fast_busy(self) -> bool:
        """A fast update (or the warm-up) is in progress."""
        return self._fast_busy

    @property
    def fast_updates(self) -> list[FastUpdate]:
        """The fast path's updates so far (empty without one)."""
        return list(self.fast.updates) if self.fast is not None else []

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """Count labels (interventions and answered queries); on every N-th step with new
        ones, queue and update the fast path (both off this thread)."""
        if self.fast is not None:
            self.fast.record(step)
        label = int(step.hitl.is_label)
        with self._lock:
            self._since += label
            self._fast_since += label
            if (step.t + 1) % self.every != 0:
                return
            if self.queue_jobs and self._since > 0:
                self._executor.submit(self._queue_logged, step.t)
            if self.fast is not None and self._fast_since > 0 and not self._fast_busy:
                self._fast_busy, self._fast_since = True, 0
                self._fast_executor.submit(self._fast_logged, step.t)

    def on_end(self, reason: str | None) -> None:
        """The sortie ended: its fast path offers nothing more and lets its cache go."""
        if self.fast is not None:
            self.fast.close()

    def close(self, *, wait_fast: bool = False) -> None:
        """Let a queueing in progress finish; start nothing more. A fast update in progress
        offers nothing (it is not waited for unless ``wait_fast``: a route switching online
        mode off answers at once)."""
        self._executor.shutdown(wait=True)
        if self.fast is not None:
            self.fast.close()
        self._fast_executor.shutdown(wait=wait_fast, cancel_futures=True)

    def _fast_logged(self, t: int | None) -> FastUpdate | None:
        assert self.fast is not None
        try:
            if t is None:
                self.fast.warm_up()
                return None
            update = self.fast.update(t)
        except Exception:  # the sortie flies on with its weights; the next N-th step retries
            log.exception("sortie %s: online fast update failed at step %s", self.sortie_id, t)
            return None
        finally:
            with self._lock:
                self._fast_busy = False
        if self.fast_notice is not None:
            self.fast_notice(update)
        return update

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
