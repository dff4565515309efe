"""`spar worker` as real processes: killed mid-job, and two of them sharing one queue."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from server.worker.requests import queue_retrain
from storage.checkpoints import active_checkpoint
from storage.jobs import get_job, list_jobs, requeue_expired
from storage.models import Checkpoint, CheckpointStatus, JobStatus
from storage.models.base import utcnow
from tests.polling import wait_for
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
    with store.sessions() as s:

        def at_epoch_2() -> bool:
            job = get_job(s, job_id)
            return job.worker == worker and (job.detail or {}).get("epoch", 0) >= 2

        wait_for(at_epoch_2, timeout, f"{worker} to get to epoch 2")


def _wait_lease_expired(store: Store, job_id: int) -> None:
    """Until the lease the job's last worker (killed, or never heard of again) held runs out."""
    with store.sessions() as s:
        expires = get_job(s, job_id).lease_expires_at
    assert expires is not None
    wait_for(lambda: utcnow() > expires, 30, "the lost worker's lease to run out")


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
        _wait_lease_expired(store, job.id)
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


def _wait_stage(store: Store, job_id: int, stage: str, timeout: float = 180) -> None:
    with store.sessions() as s:
        wait_for(
            lambda: (get_job(s, job_id).detail or {}).get("stage") == stage,
            timeout,
            f"the job to reach stage {stage!r}",
            interval_s=0.02,
        )


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_worker_killed_during_the_gate_leaves_one_checkpoint_for_the_job(store):
    """kill -9 while the gate flies: the candidate is registered, its report is not. The
    retry gates that same candidate instead of registering a second one."""
    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=store.trained, hyperparams={"epochs": 2})
    # A gate large enough that its flights take seconds (the reference flies at warm-up).
    proc = _spawn(store, "doomed", "--lease", "1", "--gate-rivers", "4", "--gate-ics", "12")
    try:
        _wait_stage(store, job.id, "gate")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    with store.sessions() as s:
        [orphan] = s.query(Checkpoint).filter(Checkpoint.parent_id == store.novice_id).all()
        assert orphan.config["job_id"] == job.id and orphan.gate_report is None
    _wait_lease_expired(store, job.id)  # then the next worker re-queues the job
    assert make_worker(store, "survivor", lease_s=5.0).run(exit_when_idle=True) == 1
    with store.sessions() as s:
        done = get_job(s, job.id)
        assert done.status is JobStatus.SUCCEEDED and done.attempts == 2, done.error
        assert done.result_checkpoint_id == orphan.id
        assert (done.detail or {})["stage_s"].keys() >= {"reused", "gate", "gated"}
        candidates = s.query(Checkpoint).filter(Checkpoint.parent_id == store.novice_id).all()
        assert [c.id for c in candidates] == [orphan.id]  # no duplicate
        assert candidates[0].gate_report is not None


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_retry_discards_a_candidate_whose_file_was_lost_and_retrains(store, tmp_path):
    """The earlier attempt's file is gone: that row is discarded (audited), the retry
    registers its own, and the job still ends with one checkpoint."""
    from sqlalchemy import select

    from core.model.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
    from storage.checkpoints import register_candidate
    from storage.jobs import claim_next_job
    from storage.models.events import AuditEvent

    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=store.trained, hyperparams={"epochs": 2})
        claim_next_job(s, worker="gone", lease_s=0.01)  # the first attempt, then lost
        net, _ = load_checkpoint(
            Path(__file__).resolve().parents[3] / "core/model/novice/novice.pt"
        )
        lost = tmp_path / "lost.pt"
        sha = save_checkpoint(lost, net, CheckpointMeta(method="SPAR-HA"))
        lost.unlink()
        orphan = register_candidate(
            s,
            method="SPAR-HA",
            config={"job_id": job.id},
            sha256=sha,
            path=str(lost),
            metrics={"loss_per_epoch": [1.0]},
            parent_id=store.novice_id,
            trained_on=store.trained,
        )
        orphan_id, orphan_sha = orphan.id, orphan.sha256
    _wait_lease_expired(store, job.id)  # the first attempt's (0.01 s) is lost
    assert make_worker(store, "survivor").run(exit_when_idle=True) == 1
    with store.sessions() as s:
        done = get_job(s, job.id)
        assert done.status is JobStatus.SUCCEEDED, done.error
        candidates = s.query(Checkpoint).filter(Checkpoint.parent_id == store.novice_id).all()
        # (SQLite may give the new row the discarded one's id: the sha256 tells them apart.)
        assert [c.id for c in candidates] == [done.result_checkpoint_id]
        assert candidates[0].sha256 != orphan_sha
        audit = s.scalars(select(AuditEvent).where(AuditEvent.action == "checkpoint.discard"))
        [event] = list(audit)
        assert event.target == f"checkpoint:{orphan_id}" and "lost.pt" in event.detail["reason"]
        assert event.detail["sha256"] == orphan_sha
