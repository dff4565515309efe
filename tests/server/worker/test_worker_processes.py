"""`spar worker` as real processes: killed mid-job, and two of them sharing one queue."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from server.worker.requests import queue_retrain
from storage.checkpoints import active_checkpoint
from storage.jobs import get_job, list_jobs, requeue_expired
from storage.models import Checkpoint, CheckpointStatus, JobStatus
from tests.server.worker.conftest import Store, make_worker

REPO = Path(__file__).resolve().parents[3]


def _spawn(store: Store, name: str, *extra: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "SPAR_DATA_DIR": str(store.data_dir)}
    argv = [sys.executable, "-m", "server.cli.main", "worker", "--url", store.url]
    argv += ["--name", name, "--gate-rivers", "1", "--gate-ics", "2", *extra]
    return subprocess.Popen(
        argv, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def _wait_running_epoch(store: Store, job_id: int, worker: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    with store.sessions() as s:
        while True:
            job = get_job(s, job_id)
            if job.worker == worker and (job.detail or {}).get("epoch", 0) >= 2:
                return
            assert time.monotonic() < deadline, f"{worker} never got to epoch 2: {job.status}"
            time.sleep(0.05)


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_worker_killed_mid_job_requeues_it_once_then_the_job_fails(store):
    with store.sessions() as s:
        job = queue_retrain(
            s, sortie_ids=store.trained, method="SPAR-H", hyperparams={"epochs": 20_000}
        )
    for attempt, name in enumerate(("doomed-1", "doomed-2"), start=1):
        proc = _spawn(store, name, "--lease", "1")
        try:
            _wait_running_epoch(store, job.id, name)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
        with store.sessions() as s:
            killed = get_job(s, job.id)
            assert killed.status is JobStatus.RUNNING and killed.attempts == attempt
        time.sleep(1.2)  # the dead worker's lease runs out
        if attempt == 1:  # any worker about to claim re-queues it; the next one takes it
            with store.sessions() as s:
                [requeued] = requeue_expired(s)
                assert requeued.status is JobStatus.QUEUED and requeued.worker is None
    # The second loss: the next worker fails the job instead of running it a third time.
    assert make_worker(store, "survivor", lease_s=1.0).run(exit_when_idle=True) == 0
    with store.sessions() as s:
        failed = get_job(s, job.id)
        assert failed.status is JobStatus.FAILED and failed.attempts == 2
        assert "lost 2 times" in (failed.error or "")
        active = active_checkpoint(s)
        assert active is not None and active.id == store.novice_id  # the policy untouched
        assert active.status is CheckpointStatus.ACTIVE


@pytest.mark.postgres
@pytest.mark.parametrize("backend", ["postgresql"], indirect=True)
def test_two_worker_processes_on_postgresql_never_run_one_job_twice(store):
    n_jobs = 12
    with store.sessions() as s:
        jobs = [
            queue_retrain(s, sortie_ids=store.trained[i % 2 : i % 2 + 1], hyperparams={"epochs": 1})
            for i in range(n_jobs)
        ]
    procs = [_spawn(store, f"pg-{i}", "--once", "--poll", "0.02") for i in range(2)]
    for proc in procs:
        _, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err.decode()[-2000:]
    with store.sessions() as s:
        done = [get_job(s, j.id) for j in jobs]
        assert [j.status for j in done] == [JobStatus.SUCCEEDED] * n_jobs
        assert all(j.attempts == 1 for j in done)  # claimed once each, never re-run
        by_worker = Counter(j.worker for j in done)
        assert set(by_worker) == {"pg-0", "pg-1"}, by_worker  # both took a share
        candidates = s.query(Checkpoint).filter(Checkpoint.parent_id == store.novice_id).all()
        per_job = Counter(c.config["job_id"] for c in candidates)
        assert per_job == Counter({j.id: 1 for j in jobs})  # one candidate per job, no double
        assert len(list(list_jobs(s, status=JobStatus.QUEUED))) == 0
