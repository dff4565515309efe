"""``spar worker``: the process that runs queued retrain jobs, one at a time.

``Worker`` (the loop: re-queue lost jobs, claim, run, repeat), ``JobRunner`` (one job:
dataset, retrain, candidate, validation gate) and ``LeaseKeeper`` (the heartbeat).
"""

from server.worker.job_runner import JobOutcome, JobRunner
from server.worker.lease import LeaseKeeper
from server.worker.process import Worker, WorkerSettings

__all__ = ["JobOutcome", "JobRunner", "LeaseKeeper", "Worker", "WorkerSettings"]
