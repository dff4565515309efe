from __future__ import annotations

from typing import TypeVar

import pytest
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from storage.audit import list_audit
from storage.checkpoints import (
    active_checkpoint,
    get_checkpoint,
    has_checkpoints,
    lineage,
    list_checkpoints,
    promote,
    register_candidate,
    reload_checkpoint,
    retire,
    rollback,
    rollback_to,
    set_gate_report,
    trained_on,
)
from storage.db import make_engine, make_sessionmaker
from storage.errors import (
    CheckpointStateError,
    DeletionRefusedError,
    GateNotPassedError,
    InvalidRecordError,
    NotFoundError,
    UnknownSortieError,
)
from storage.jobs import enqueue_retrain
from storage.models import AuditEvent, Checkpoint, CheckpointStatus, Sortie, Step
from storage.models.base import utcnow
from storage.recorder import SortieRecorder
from storage.sorties import delete_sortie
from tests.exact import raises_exactly
from tests.storage.rollouts import record_rollout, synthetic_rollout

T = TypeVar("T")


def _row(session: Session, model: type[T], key: int) -> T:
    """The row with this key (the test fails if there is none)."""
    row = session.get(model, key)
    assert row is not None, f"no {model.__name__} {key}"
    return row


def _sha(i: int) -> str:
    return f"{i:064x}"


def _candidate(session, i: int, *, gate_passed: bool | None = True, **kw):
    checkpoint = register_candidate(
        session, method="spar-h", config={"eta": 0.05}, sha256=_sha(i), path=f"ckpt/{i}.pt", **kw
    )
    if gate_passed is not None:
        failures = [] if gate_passed else ["simulated: coverage 0.1 vs active 0.4"]
        set_gate_report(session, checkpoint.id, {"passed": gate_passed, "failures": failures})
    return checkpoint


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


def test_a_candidate_is_promoted_past_a_failed_or_missing_gate_only_with_a_reason(session):
    root = _candidate(session, 11, gate_passed=None)
    promote(session, root.id)  # a root (the shipped novice) has no gate to pass
    failed = _candidate(session, 12, parent_id=root.id, gate_passed=False)
    ungated = _candidate(session, 13, parent_id=root.id, gate_passed=None)
    with pytest.raises(GateNotPassedError, match="failed the validation gate: simulated"):
        promote(session, failed.id)
    with pytest.raises(GateNotPassedError, match="no validation gate report"):
        promote(session, ungated.id, override_reason="   ")
    session.expire_all()
    active = active_checkpoint(session)
    assert active is not None and active.id == root.id  # nothing changed
    promote(session, failed.id, override_reason="field test needs it; sim eval is stale")
    override = [e for e in list_audit(session) if e.action == "checkpoint.promote_override"]
    assert len(override) == 1 and override[0].target == f"checkpoint:{failed.id}"
    assert override[0].detail["reason"] == "field test needs it; sim eval is stale"
    assert "simulated" in override[0].detail["overrode"]


def test_rollback_to_reaches_any_checkpoint_that_was_active(session):
    root = _candidate(session, 21, gate_passed=None)
    promote(session, root.id)
    a = _candidate(session, 22, parent_id=root.id)
    promote(session, a.id)
    b = _candidate(session, 23, parent_id=a.id)
    promote(session, b.id)
    never = _candidate(session, 24, parent_id=b.id, gate_passed=False)
    assert rollback_to(session, root.id).id == root.id
    session.expire_all()
    assert get_checkpoint(session, b.id).status is CheckpointStatus.RETIRED
    assert rollback_to(session, b.id).id == b.id
    with pytest.raises(CheckpointStateError, match="never active"):
        rollback_to(session, never.id)
    with pytest.raises(CheckpointStateError, match="already active"):
        rollback_to(session, b.id)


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


def test_registry_refusals_say_exactly_why(session):
    with raises_exactly(
        InvalidRecordError, f"sha256 must be 64 lowercase hex digits, got {'AB' * 32!r}"
    ):
        register_candidate(session, method="x", config={}, sha256="AB" * 32, path="p")
    with raises_exactly(NotFoundError, "parent checkpoint 999 does not exist"):
        _candidate(session, 1, parent_id=999)
    with raises_exactly(UnknownSortieError, "sorties [424242, 424243] do not exist"):
        _candidate(session, 1, trained_on=[424243, 424242])
    with raises_exactly(NotFoundError, "checkpoint 999 does not exist"):
        get_checkpoint(session, 999)
    with raises_exactly(NotFoundError, "checkpoint 999 does not exist"):
        trained_on(session, 999)
    with raises_exactly(CheckpointStateError, "no active checkpoint to roll back"):
        rollback(session)
    root = _candidate(session, 1)
    promote(session, root.id)
    with raises_exactly(CheckpointStateError, f"checkpoint {root.id} is already active"):
        promote(session, root.id)
    with raises_exactly(
        CheckpointStateError, f"checkpoint {root.id} has no parent: nothing to roll back to"
    ):
        rollback(session)
    retire(session, root.id)
    with raises_exactly(CheckpointStateError, f"checkpoint {root.id} is already retired"):
        retire(session, root.id)
    with pytest.raises(
        InvalidRecordError, match=r"^checkpoint refused: .*(unique|UNIQUE|duplicate)"
    ):
        _candidate(session, 1)


def test_the_registry_records_what_it_was_given_and_audits_every_change(
    engine, session, world, db_url
):
    recorder = SortieRecorder(engine)
    a, b = (
        record_rollout(recorder, synthetic_rollout(seed=s, n_steps=2), vehicle_id=world.vehicle_id)
        for s in (1, 2)
    )
    actor = world.admin.id
    root = _candidate(session, 1, actor_id=actor)
    child = register_candidate(
        session,
        method="spar-h",
        config={"eta": 0.05, "K": 5},
        sha256=_sha(2),
        path="ckpt/2.pt",
        metrics={"return": 3.0},
        parent_id=root.id,
        trained_on=[b, a, b],
        actor_id=actor,
    )
    set_gate_report(session, child.id, {"passed": True, "failures": []})
    assert root.metrics == {} and root.status is CheckpointStatus.CANDIDATE
    assert list(trained_on(session, child.id)) == sorted([a, b])
    assert [c.id for c in lineage(session, root.id)] == [root.id]
    before = utcnow()
    promoted = promote(session, root.id, actor_id=actor)
    assert promoted.status is CheckpointStatus.ACTIVE
    assert promoted.promoted_at is not None and promoted.promoted_at >= before
    promote(session, child.id, actor_id=actor)
    rollback(session, actor_id=actor)
    retire(session, root.id, actor_id=actor)
    other_engine = make_engine(db_url)  # only what was committed
    try:
        with make_sessionmaker(other_engine)() as other:
            stored = other.get(Checkpoint, child.id)
            assert stored is not None
            assert (stored.method, stored.config, stored.path, stored.metrics) == (
                "spar-h",
                {"eta": 0.05, "K": 5},
                "ckpt/2.pt",
                {"return": 3.0},
            )
            assert stored.parent_id == root.id and stored.status is CheckpointStatus.RETIRED
            assert _row(other, Checkpoint, root.id).status is CheckpointStatus.RETIRED
            events = other.scalars(select(AuditEvent).order_by(AuditEvent.id)).all()
            assert [(e.action, e.actor_id, e.target) for e in events] == [
                ("checkpoint.register", actor, f"checkpoint:{root.id}"),
                ("checkpoint.register", actor, f"checkpoint:{child.id}"),
                ("checkpoint.promote", actor, f"checkpoint:{root.id}"),
                ("checkpoint.promote", actor, f"checkpoint:{child.id}"),
                ("checkpoint.promote", actor, f"checkpoint:{root.id}"),
                ("checkpoint.rollback", actor, f"checkpoint:{child.id}"),
                ("checkpoint.retire", actor, f"checkpoint:{root.id}"),
            ]
            assert events[1].detail == {
                "method": "spar-h",
                "sha256": _sha(2),
                "trained_on": sorted([a, b]),
            }
            assert [e.detail for e in events[2:5]] == [
                {"retired": None},
                {"retired": root.id},
                {"retired": child.id},
            ]
    finally:
        other_engine.dispose()


def test_rollback_to_an_earlier_checkpoint_is_audited_with_what_it_replaced(session, world):
    actor = world.admin.id
    root = _candidate(session, 31, gate_passed=None)
    promote(session, root.id, actor_id=actor)
    child = _candidate(session, 32, parent_id=root.id)
    promote(session, child.id, actor_id=actor)
    never = _candidate(session, 33, parent_id=child.id)
    with raises_exactly(
        CheckpointStateError,
        f"checkpoint {never.id} was never active: promote it instead (the gate applies)",
    ):
        rollback_to(session, never.id)
    with raises_exactly(CheckpointStateError, f"checkpoint {child.id} is already active"):
        rollback_to(session, child.id)
    assert rollback_to(session, root.id, actor_id=actor).status is CheckpointStatus.ACTIVE
    retire(session, root.id)
    assert rollback_to(session, child.id, actor_id=actor).id == child.id  # nothing was active
    events = session.scalars(
        select(AuditEvent)
        .where(AuditEvent.action.in_(["checkpoint.rollback", "checkpoint.promote"]))
        .order_by(AuditEvent.id)
    ).all()
    assert [(e.action, e.actor_id, e.target, e.detail) for e in events[2:]] == [
        ("checkpoint.promote", actor, f"checkpoint:{root.id}", {"retired": child.id}),
        ("checkpoint.rollback", actor, f"checkpoint:{child.id}", {"to": root.id}),
        ("checkpoint.promote", actor, f"checkpoint:{child.id}", {"retired": None}),
        ("checkpoint.rollback", actor, "checkpoint:None", {"to": child.id}),
    ]


def test_lineage_stops_at_a_parent_cycle_written_around_the_registry(session):
    a = _candidate(session, 41)
    b = _candidate(session, 42, parent_id=a.id)
    session.execute(update(Checkpoint).where(Checkpoint.id == a.id).values(parent_id=b.id))
    session.commit()
    session.expire_all()
    assert [c.id for c in lineage(session, b.id)] == [a.id, b.id]


def test_a_jobs_candidates_are_found_by_its_id_and_a_never_flown_one_can_be_discarded(
    engine, session, world
):
    from storage.checkpoints import discard_candidate, job_candidates

    recorder = SortieRecorder(engine)
    sortie = record_rollout(
        recorder, synthetic_rollout(seed=1, n_steps=4), vehicle_id=world.vehicle_id
    )
    root = _candidate(session, 1)
    promote(session, root.id)
    job = enqueue_retrain(session, method="SPAR-HA", sortie_ids=[sortie])
    other = enqueue_retrain(session, method="SPAR-HA", sortie_ids=[sortie])

    def of_job(i: int, job_id: int) -> Checkpoint:
        return register_candidate(
            session,
            method="SPAR-HA",
            config={"job_id": job_id},
            sha256=_sha(i),
            path=f"ckpt/{i}.pt",
            parent_id=root.id,
            trained_on=[sortie],
        )

    first, second, elsewhere = of_job(2, job.id), of_job(3, job.id), of_job(4, other.id)
    assert [c.id for c in job_candidates(session, job.id)] == [first.id, second.id]
    assert [c.id for c in job_candidates(session, other.id)] == [elsewhere.id]
    assert list(job_candidates(session, 424242)) == []

    discard_candidate(session, second.id, reason="a duplicate", actor_id=world.admin.id)
    assert [c.id for c in job_candidates(session, job.id)] == [first.id]
    assert session.get(Checkpoint, second.id) is None
    [event] = [e for e in list_audit(session) if e.action == "checkpoint.discard"]
    assert event.target == f"checkpoint:{second.id}" and event.actor_id == world.admin.id
    assert event.detail == {"reason": "a duplicate", "sha256": _sha(3), "path": "ckpt/3.pt"}
    assert list(trained_on(session, first.id)) == [sortie]  # the others keep their provenance

    child = register_candidate(
        session, method="SPAR-HA", config={}, sha256=_sha(5), path="c.pt", parent_id=first.id
    )
    with pytest.raises(DeletionRefusedError, match="is a parent"):
        discard_candidate(session, first.id, reason="x")
    with pytest.raises(DeletionRefusedError, match="has been active"):
        discard_candidate(session, root.id, reason="x")
    promote(session, child.id, override_reason="flown by hand")
    with pytest.raises(DeletionRefusedError, match="has been active"):
        discard_candidate(session, child.id, reason="x")
    with pytest.raises(NotFoundError):
        discard_candidate(session, 424242, reason="x")
    assert session.get(Checkpoint, first.id) is not None
    from storage.jobs import claim_next_job, succeed_job

    while (claimed := claim_next_job(session, worker="w")) is not None and claimed.id != other.id:
        pass
    succeed_job(session, other.id, result_checkpoint_id=elsewhere.id, worker="w")
    with pytest.raises(DeletionRefusedError, match="a job's result"):
        discard_candidate(session, elsewhere.id, reason="x")


def test_the_registry_lists_newest_first_and_says_whether_it_holds_any(session):
    assert not has_checkpoints(session) and list(list_checkpoints(session)) == []
    made = [_candidate(session, i) for i in (1, 2, 3)]
    assert has_checkpoints(session)
    assert [c.id for c in list_checkpoints(session)] == [c.id for c in reversed(made)]


def test_a_reloaded_checkpoint_shows_what_another_session_committed(engine, session):
    row = _candidate(session, 1)
    assert row.status is CheckpointStatus.CANDIDATE
    with make_sessionmaker(engine)() as other:
        promote(other, row.id)
    assert row.status is CheckpointStatus.CANDIDATE  # loaded before, not read again
    assert reload_checkpoint(session, row) is row
    assert row.status is CheckpointStatus.ACTIVE and row.promoted_at is not None
