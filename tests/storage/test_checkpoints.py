from __future__ import annotations

import pytest
from sqlalchemy import func, select

from storage.checkpoints import (
    active_checkpoint,
    get_checkpoint,
    lineage,
    promote,
    register_candidate,
    retire,
    rollback,
    trained_on,
)
from storage.errors import (
    CheckpointStateError,
    DeletionRefusedError,
    InvalidRecordError,
    UnknownSortieError,
)
from storage.jobs import enqueue_retrain
from storage.models import CheckpointStatus, Sortie, Step
from storage.recorder import SortieRecorder
from storage.sorties import delete_sortie
from tests.storage.rollouts import record_rollout, synthetic_rollout


def _sha(i: int) -> str:
    return f"{i:064x}"


def _candidate(session, i: int, **kw):
    return register_candidate(
        session, method="spar-h", config={"eta": 0.05}, sha256=_sha(i), path=f"ckpt/{i}.pt", **kw
    )


def test_promote_keeps_one_active_and_rollback_walks_up_the_lineage(session):
    root = _candidate(session, 1)
    promote(session, root.id)
    child = _candidate(session, 2, parent_id=root.id, metrics={"return": 3.0})
    grandchild = _candidate(session, 3, parent_id=child.id)
    promote(session, child.id)
    promote(session, grandchild.id)
    session.expire_all()
    active = active_checkpoint(session)
    assert active is not None and active.id == grandchild.id
    assert get_checkpoint(session, child.id).status is CheckpointStatus.RETIRED
    assert [c.id for c in lineage(session, grandchild.id)] == [root.id, child.id, grandchild.id]
    assert rollback(session).id == child.id
    assert rollback(session).id == root.id
    session.expire_all()
    assert get_checkpoint(session, grandchild.id).status is CheckpointStatus.RETIRED
    with pytest.raises(CheckpointStateError, match="no parent"):
        rollback(session)
    with pytest.raises(CheckpointStateError, match="already active"):
        promote(session, root.id)


def test_bad_checkpoints_are_refused(session):
    with pytest.raises(InvalidRecordError, match="sha256"):
        register_candidate(session, method="x", config={}, sha256="abc", path="p")
    with pytest.raises(UnknownSortieError):
        _candidate(session, 9, trained_on=[424242])
    _candidate(session, 5)
    with pytest.raises(InvalidRecordError, match="refused"):
        _candidate(session, 5)  # same weights twice


def test_retire_takes_a_candidate_or_the_active_checkpoint_out_of_service(session):
    rejected, flown = _candidate(session, 6), _candidate(session, 8)
    assert retire(session, rejected.id).status is CheckpointStatus.RETIRED
    promote(session, flown.id)
    assert retire(session, flown.id).status is CheckpointStatus.RETIRED
    session.expire_all()
    assert active_checkpoint(session) is None  # the active one was retired: nothing flies
    for checkpoint_id in (rejected.id, flown.id):
        assert get_checkpoint(session, checkpoint_id).status is CheckpointStatus.RETIRED
    with pytest.raises(CheckpointStateError, match="already retired"):
        retire(session, flown.id)


def test_a_sortie_a_checkpoint_was_trained_on_cannot_be_deleted(engine, session, world):
    recorder = SortieRecorder(engine)
    used, spare = (
        record_rollout(recorder, synthetic_rollout(seed=s, n_steps=4), vehicle_id=world.vehicle_id)
        for s in (1, 2)
    )
    ckpt = _candidate(session, 7, trained_on=[used])
    assert list(trained_on(session, ckpt.id)) == [used]
    with pytest.raises(DeletionRefusedError, match=f"checkpoints \\[{ckpt.id}\\] were trained"):
        delete_sortie(session, used)
    assert session.scalar(select(func.count()).select_from(Step).where(Step.sortie_id == used)) == 4
    enqueue_retrain(session, method="spar-h", sortie_ids=[spare])
    with pytest.raises(DeletionRefusedError, match="retrain jobs"):
        delete_sortie(session, spare)
    lone = record_rollout(
        recorder, synthetic_rollout(seed=3, n_steps=3), vehicle_id=world.vehicle_id
    )
    delete_sortie(session, lone, actor_id=world.admin.id)
    assert session.get(Sortie, lone) is None
    assert session.scalar(select(func.count()).select_from(Step).where(Step.sortie_id == lone)) == 0
