from __future__ import annotations

from datetime import timedelta

import pytest

from storage.checkpoints import register_candidate
from storage.errors import JobTransitionError, UnknownSortieError
from storage.jobs import (
    cancel_job,
    claim_next_job,
    enqueue_retrain,
    fail_job,
    get_job,
    heartbeat,
    report_progress,
    requeue_expired,
    succeed_job,
)
from storage.models import JobStatus
from storage.models.base import utcnow
from storage.recorder import SortieRecorder


@pytest.fixture
def sortie(engine, world) -> int:
    return SortieRecorder(engine).start_sortie(vehicle_id=world.vehicle_id)


def test_jobs_are_claimed_oldest_first_and_run_to_an_end(session, sortie, world):
    first = enqueue_retrain(
        session, method="spar-h", sortie_ids=[sortie], requested_by_id=world.admin.id
    )
    second = enqueue_retrain(session, method="iwr", sortie_ids=[sortie])
    claimed = claim_next_job(session, worker="w1")
    assert claimed is not None
    assert claimed.id == first.id and claimed.status is JobStatus.RUNNING and claimed.worker == "w1"
    assert report_progress(session, first.id, 0.5) is JobStatus.RUNNING
    ckpt = register_candidate(session, method="spar-h", config={}, sha256="a" * 64, path="p")
    done = succeed_job(session, first.id, result_checkpoint_id=ckpt.id)
    assert done.status is JobStatus.SUCCEEDED and done.progress == 1.0 and done.finished_at
    second_claim = claim_next_job(session, worker="w2")
    assert second_claim is not None and second_claim.id == second.id
    failed = fail_job(session, second.id, error="loss was NaN")
    assert failed.status is JobStatus.FAILED and failed.error == "loss was NaN"
    assert claim_next_job(session, worker="w3") is None


def test_invalid_transitions_are_refused_with_the_current_status(session, sortie):
    job = enqueue_retrain(session, method="spar-h", sortie_ids=[sortie])
    with pytest.raises(JobTransitionError, match="is queued; it cannot become failed"):
        fail_job(session, job.id, error="x")
    cancel_job(session, job.id)
    with pytest.raises(JobTransitionError, match="is cancelled"):
        cancel_job(session, job.id)
    assert claim_next_job(session, worker="w") is None
    running = enqueue_retrain(session, method="spar-h", sortie_ids=[sortie])
    claim_next_job(session, worker="w")
    cancel_job(session, running.id)
    # The worker learns of the cancel from its next progress report.
    assert report_progress(session, running.id, 0.9) is JobStatus.CANCELLED
    with pytest.raises(JobTransitionError):
        report_progress(session, running.id, 1.5)


def test_a_job_over_unknown_sorties_is_refused(session):
    with pytest.raises(UnknownSortieError):
        enqueue_retrain(session, method="spar-h", sortie_ids=[5, 6])
    with pytest.raises(UnknownSortieError):
        enqueue_retrain(session, method="spar-h", sortie_ids=[])


def test_a_lost_lease_requeues_the_job_once_then_fails_it(session, sortie):
    job = enqueue_retrain(session, method="spar-h", sortie_ids=[sortie])
    first = claim_next_job(session, worker="dead-1", lease_s=10)
    assert first is not None and first.attempts == 1 and first.lease_expires_at is not None
    assert requeue_expired(session) == []  # the lease still runs
    later = utcnow() + timedelta(seconds=11)
    [requeued] = requeue_expired(session, now=later)
    assert requeued.status is JobStatus.QUEUED and requeued.worker is None
    assert "dead-1" in (requeued.error or "")
    second = claim_next_job(session, worker="dead-2", lease_s=10)
    assert second is not None and second.id == job.id and second.attempts == 2
    [failed] = requeue_expired(session, now=utcnow() + timedelta(seconds=11))
    assert failed.status is JobStatus.FAILED and "lost 2 times" in (failed.error or "")
    assert claim_next_job(session, worker="w") is None


def test_a_heartbeat_keeps_the_job_and_a_stale_worker_cannot_finish_it(session, sortie):
    job = enqueue_retrain(session, method="spar-h", sortie_ids=[sortie])
    claim_next_job(session, worker="w1", lease_s=10)
    assert heartbeat(session, job.id, worker="w1", lease_s=60)
    assert requeue_expired(session, now=utcnow() + timedelta(seconds=30)) == []
    assert not heartbeat(session, job.id, worker="w2")  # not w2's job
    [_] = requeue_expired(session, now=utcnow() + timedelta(seconds=61))
    claim_next_job(session, worker="w2", lease_s=60)
    assert not heartbeat(session, job.id, worker="w1")  # w1 came back too late
    with pytest.raises(JobTransitionError, match="no longer held by worker w1"):
        fail_job(session, job.id, error="late", worker="w1")
    assert get_job(session, job.id).worker == "w2"
    cancel_job(session, job.id)
    assert not heartbeat(session, job.id, worker="w2")  # a cancelled job is nobody's


def test_higher_priority_jobs_are_claimed_first(session, sortie):
    normal = enqueue_retrain(session, method="spar-h", sortie_ids=[sortie])
    online = enqueue_retrain(session, method="spar-ha", sortie_ids=[sortie], priority=10)
    claims = [claim_next_job(session, worker="w") for _ in range(2)]
    assert [c.id if c is not None else None for c in claims] == [online.id, normal.id]


def test_recorded_interventions_count_the_intervened_steps_of_the_sorties(engine, session, world):
    from storage.jobs import recorded_interventions
    from tests.storage.rollouts import record_rollout, synthetic_rollout

    recorder = SortieRecorder(engine)
    rollouts = [synthetic_rollout(seed=s, n_steps=n) for s, n in ((1, 12), (2, 30))]
    ids = [record_rollout(recorder, r, vehicle_id=world.vehicle_id) for r in rollouts]
    expected = [sum(s.intervened for s in r.steps) for r in rollouts]
    assert all(expected)
    assert recorded_interventions(session, ids[:1]) == expected[0]
    assert recorded_interventions(session, ids) == sum(expected)
    assert recorded_interventions(session, []) == 0
    assert recorded_interventions(session, [424242]) == 0
