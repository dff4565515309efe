from __future__ import annotations

import pytest

from storage.checkpoints import register_candidate
from storage.errors import JobTransitionError, UnknownSortieError
from storage.jobs import (
    cancel_job,
    claim_next_job,
    enqueue_retrain,
    fail_job,
    report_progress,
    succeed_job,
)
from storage.models import JobStatus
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
