from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest
from sqlalchemy import delete, func, insert, select, text, update
from sqlalchemy.exc import DBAPIError
from sqlalchemy.sql import Executable

from core.buffer import BufferError, HitlStep
from storage.checkpoints import register_candidate
from storage.dataset import build_buffer, build_preferences
from storage.db import make_engine, make_sessionmaker
from storage.errors import (
    AuthError,
    DeletionRefusedError,
    InvalidRecordError,
    MissingStepError,
    NotFoundError,
)
from storage.models import Relabel, SortieDeletionPermit, Step, User
from storage.recorder import SortieRecorder, StepRecord
from storage.relabels import (
    Decision,
    decision_history,
    latest_relabel,
    latest_relabels,
    relabel_step,
)
from storage.sorties import delete_sortie
from tests.exact import raises_exactly
from tests.storage.rollouts import record_rollout, synthetic_rollout


@pytest.fixture
def recorded(engine, session, world):
    rollout = synthetic_rollout(seed=11, n_steps=12)
    sortie = record_rollout(SortieRecorder(engine), rollout, vehicle_id=world.vehicle_id)
    steps = session.scalars(select(Step).where(Step.sortie_id == sortie).order_by(Step.t)).all()
    return sortie, rollout, steps


def test_latest_revision_wins_and_the_original_is_kept(session, world, recorded):
    sortie, rollout, steps = recorded
    approved = next(s for s in steps if not s.intervened)
    # A missed intervention: the annotator says the agent should have been overridden.
    relabel_step(
        session,
        step_id=approved.id,
        author_id=world.annotator.id,
        reason="should have turned left",
        intervened=True,
        human_action=(1, 0, 1, 1),
    )
    relabel_step(
        session, step_id=approved.id, author_id=world.admin.id, reason="and it was bad", label=-1.0
    )
    step = build_buffer(session, [sortie]).episodes[0][approved.t]
    assert step.relabelled and step.intervened and step.human_action == (1, 0, 1, 1)
    assert step.label == -1.0
    assert step.executed_action == rollout.steps[approved.t].executed_action  # a^e as flown
    assert step.is_preference
    history = decision_history(session, approved.id)
    assert [h.revision for h in history] == [0, 1, 2]
    assert history[0].decision.intervened is False and history[0].decision.human_action is None
    session.refresh(approved)
    assert approved.intervened is False and approved.human_action is None  # never overwritten


def test_a_wrong_override_relabelled_leaves_d_pref(session, world, recorded):
    sortie, _, steps = recorded
    before = build_preferences(build_buffer(session, [sortie]))
    target = steps[before[0].t]
    relabel_step(
        session,
        step_id=target.id,
        author_id=world.annotator.id,
        reason="override was wrong",
        intervened=False,
        human_action=None,
    )
    after = build_preferences(build_buffer(session, [sortie]))
    assert [p.t for p in after] == [p.t for p in before[1:]]


def test_an_exclusion_is_honoured_and_the_step_kept_in_sequence(session, world, recorded):
    sortie, _, steps = recorded
    pref_t = build_preferences(build_buffer(session, [sortie]))[0].t
    relabel_step(
        session,
        step_id=steps[pref_t].id,
        author_id=world.annotator.id,
        reason="glare",
        excluded=True,
    )
    buffer = build_buffer(session, [sortie])
    assert buffer.n_steps == len(steps)
    assert buffer.episodes[0][pref_t].excluded
    assert pref_t not in [p.t for p in build_preferences(buffer)]


def test_bad_relabels_are_refused_and_nothing_is_written(session, world, recorded):
    _, _, steps = recorded
    cases = [
        (MissingStepError, dict(step_id=10_000, author_id=world.annotator.id, reason="x")),
        (AuthError, dict(step_id=steps[0].id, author_id=world.overseer.id, reason="x")),
        (InvalidRecordError, dict(step_id=steps[0].id, author_id=world.annotator.id, reason=" ")),
        (
            InvalidRecordError,
            dict(
                step_id=steps[0].id,
                author_id=world.annotator.id,
                reason="x",
                human_action=(3, 1, 1, 1),
                intervened=True,
            ),
        ),
        (
            InvalidRecordError,
            dict(
                step_id=steps[0].id,
                author_id=world.annotator.id,
                reason="x",
                human_action=None,
                intervened=True,
            ),
        ),
    ]
    for error, kwargs in cases:
        with pytest.raises(error):
            relabel_step(session, **kwargs)
    assert session.scalar(select(func.count()).select_from(Relabel)) == 0


def test_the_database_refuses_to_edit_steps_or_relabels(engine, session, world, recorded):
    _, _, steps = recorded
    relabel_step(session, step_id=steps[0].id, author_id=world.annotator.id, reason="x", label=1.0)
    recorded_label = steps[0].label
    for statement in (
        update(Step).where(Step.id == steps[0].id).values(label=recorded_label + 5.0),
        update(Relabel).values(reason="rewritten"),
    ):
        with pytest.raises(DBAPIError, match="append-only"), engine.begin() as conn:
            conn.execute(statement)
    session.expire_all()
    assert session.scalars(select(Relabel.reason)).all() == ["x"]
    assert session.scalar(select(Step.label).where(Step.id == steps[0].id)) == recorded_label


def test_only_a_relabelled_step_may_differ_from_what_was_executed():
    obs = np.zeros(256, dtype=np.uint8)
    missed: dict[str, Any] = dict(
        obs=obs, agent_action=(1, 1, 0, 1), human_action=(1, 0, 1, 1), intervened=True
    )
    with pytest.raises(BufferError, match="executed action is the human's"):
        HitlStep(executed_action=(1, 1, 0, 1), **missed)
    step = HitlStep(executed_action=(1, 1, 0, 1), relabelled=True, **missed)
    assert step.is_preference
    with pytest.raises(BufferError, match="needs the human action"):
        HitlStep(
            obs=obs,
            agent_action=(1, 1, 1, 1),
            human_action=None,
            executed_action=(1, 1, 1, 1),
            intervened=True,
            relabelled=True,
        )


def test_the_database_refuses_to_delete_steps_or_relabels(engine, session, world, recorded):
    sortie, _, steps = recorded
    relabel_step(session, step_id=steps[0].id, author_id=world.annotator.id, reason="x", label=1.0)
    statements: list[Executable] = [
        delete(Relabel),
        delete(Step).where(Step.id == steps[-1].id),
        delete(Step).where(Step.sortie_id == sortie),
    ]
    if engine.dialect.name == "postgresql":
        statements += [text("TRUNCATE relabels"), text("TRUNCATE steps CASCADE")]
    for statement in statements:
        with pytest.raises(DBAPIError, match="append-only"), engine.begin() as conn:
            conn.execute(statement)
    session.expire_all()
    assert session.scalar(select(func.count()).select_from(Step)) == len(steps)
    assert session.scalar(select(func.count()).select_from(Relabel)) == 1


def test_only_the_sortie_deletion_path_removes_steps_and_relabels(engine, session, world, recorded):
    sortie, _, steps = recorded
    relabel_step(session, step_id=steps[2].id, author_id=world.annotator.id, reason="x", label=1.0)
    delete_sortie(session, sortie, actor_id=world.admin.id)
    assert session.scalar(select(func.count()).select_from(Step)) == 0
    assert session.scalar(select(func.count()).select_from(Relabel)) == 0
    assert session.scalar(select(func.count()).select_from(SortieDeletionPermit)) == 0


def test_a_permit_does_not_free_the_steps_of_a_sortie_a_checkpoint_learnt_from(
    engine, session, world, recorded
):
    # The triggers repeat delete_sortie's own refusal, so no other path can get round it.
    sortie, _, steps = recorded
    relabel_step(session, step_id=steps[0].id, author_id=world.annotator.id, reason="x", label=1.0)
    register_candidate(
        session, method="spar-h", config={}, sha256="c" * 64, path="c.pt", trained_on=[sortie]
    )
    for statement in (delete(Relabel), delete(Step).where(Step.sortie_id == sortie)):
        with pytest.raises(DBAPIError, match="checkpoint was trained"), engine.begin() as conn:
            conn.execute(insert(SortieDeletionPermit).values(sortie_id=sortie))
            conn.execute(statement)
    with pytest.raises(DeletionRefusedError, match="were trained on it"):
        delete_sortie(session, sortie)
    assert session.scalar(select(func.count()).select_from(Step)) == len(steps)


def test_relabel_refusals_say_exactly_why(session, world, recorded):
    _, _, steps = recorded
    step = steps[0].id
    session.execute(update(User).where(User.id == world.admin.id).values(disabled=True))
    session.commit()
    cases = [
        (
            MissingStepError,
            dict(step_id=10_000, author_id=world.annotator.id, reason="x"),
            "step 10000 does not exist; nothing was relabelled",
        ),
        (NotFoundError, dict(step_id=step, author_id=4242, reason="x"), "user 4242 does not exist"),
        (
            AuthError,
            dict(step_id=step, author_id=world.overseer.id, reason="x"),
            "user 'otto' (overseer) may not relabel steps",
        ),
        (
            AuthError,
            dict(step_id=step, author_id=world.admin.id, reason="x"),
            "user 'ada' (admin) may not relabel steps",  # disabled
        ),
        (
            InvalidRecordError,
            dict(step_id=step, author_id=world.annotator.id, reason=""),
            "a relabel needs a reason",
        ),
        (
            InvalidRecordError,
            dict(
                step_id=step,
                author_id=world.annotator.id,
                reason="x",
                intervened=True,
                human_action=None,
            ),
            "an intervened decision needs the human action",
        ),
    ]
    for error, kwargs, message in cases:
        with raises_exactly(error, message):
            relabel_step(session, **kwargs)
    with raises_exactly(InvalidRecordError, "label must be finite, got nan"):
        relabel_step(
            session, step_id=step, author_id=world.annotator.id, reason="x", label=float("nan")
        )
    with pytest.raises(InvalidRecordError, match=r"^human action is outside the action space: "):
        relabel_step(
            session,
            step_id=step,
            author_id=world.annotator.id,
            reason="x",
            intervened=True,
            human_action=(1, 1, 1, 5),
        )
    with raises_exactly(MissingStepError, "step 10000 does not exist"):
        decision_history(session, 10_000)
    assert session.scalar(select(func.count()).select_from(Relabel)) == 0


def test_each_revision_keeps_what_it_does_not_change(engine, session, world, recorded, db_url):
    _, _, steps = recorded
    step = next(s for s in steps if s.intervened and s.human_action != s.agent_action)
    recorded_human = decision_history(session, step.id)[0].decision.human_action
    assert recorded_human is not None
    first = relabel_step(
        session, step_id=step.id, author_id=world.annotator.id, reason="  glare  ", label=-1.0
    )
    second = relabel_step(
        session, step_id=step.id, author_id=world.admin.id, reason="skip", excluded=True
    )
    third = relabel_step(
        session,
        step_id=step.id,
        author_id=world.annotator.id,
        reason="no override",
        intervened=False,
        human_action=None,
    )
    assert [first.revision, second.revision, third.revision] == [1, 2, 3]
    other = make_engine(db_url)  # what was committed
    try:
        with make_sessionmaker(other)() as fresh:
            history = decision_history(fresh, step.id)
            got_latest = latest_relabel(fresh, step.id)
    finally:
        other.dispose()
    assert got_latest is not None and got_latest.revision == 3
    assert [(h.revision, h.author_id, h.reason) for h in history] == [
        (0, step.decided_by_id, None),
        (1, world.annotator.id, "glare"),
        (2, world.admin.id, "skip"),
        (3, world.annotator.id, "no override"),
    ]
    assert history[0].created_at == step.recorded_at
    decisions = [h.decision for h in history]
    assert decisions[1] == Decision(recorded_human, True, -1.0, False)
    assert decisions[2] == Decision(recorded_human, True, -1.0, True)
    assert decisions[3] == Decision(None, False, -1.0, True)
    assert latest_relabel(session, next(s.id for s in steps if s.id != step.id)) is None


def test_the_history_is_in_revision_order_with_who_and_when(engine, session, world):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    decided = datetime(2026, 12, 2, 10, 0, tzinfo=UTC)
    step_id = recorder.record_step(
        sortie,
        StepRecord(
            t=0,
            obs=np.zeros(256, dtype=np.uint8),
            agent_action=(1, 1, 0, 1),
            executed_action=(1, 1, 0, 1),
            intervened=False,
            label=0.5,
            excluded=True,
            decided_by_id=world.overseer.id,
        ),
    )
    # Revisions written out of order (an import, a repair): the history still sorts them.
    for revision, author in ((2, world.admin.id), (1, world.annotator.id)):
        session.add(
            Relabel(
                step_id=step_id,
                revision=revision,
                author_id=author,
                created_at=decided + timedelta(minutes=revision),
                reason=f"r{revision}",
                human_action=None,
                intervened=False,
                label=float(revision),
                excluded=False,
            )
        )
        session.commit()
    history = decision_history(session, step_id)
    assert [(h.revision, h.author_id, h.reason) for h in history] == [
        (0, world.overseer.id, None),
        (1, world.annotator.id, "r1"),
        (2, world.admin.id, "r2"),
    ]
    assert [h.created_at for h in history[1:]] == [
        decided + timedelta(minutes=1),
        decided + timedelta(minutes=2),
    ]
    assert history[0].created_at is not None
    assert history[0].decision == Decision(None, False, 0.5, True)  # as recorded


def test_latest_relabels_are_each_steps_winning_revision_by_step_or_by_sortie(
    engine, session, world
):
    recorder = SortieRecorder(engine)
    first, second = (
        record_rollout(recorder, synthetic_rollout(seed=s, n_steps=5), vehicle_id=world.vehicle_id)
        for s in (31, 32)
    )
    steps = {
        sortie: session.scalars(select(Step).where(Step.sortie_id == sortie).order_by(Step.t)).all()
        for sortie in (first, second)
    }
    a, b, c = steps[first][1], steps[first][3], steps[second][0]
    for step, labels in ((a, (0.5, -0.5, 1.0)), (b, (0.25,)), (c, (-1.0, 0.0))):
        for label in labels:
            relabel_step(
                session, step_id=step.id, author_id=world.annotator.id, reason="r", label=label
            )

    by_steps = latest_relabels(session, step_ids=[a.id, b.id, c.id, steps[first][0].id])
    assert {k: (r.revision, r.label) for k, r in by_steps.items()} == {
        a.id: (3, 1.0),
        b.id: (1, 0.25),
        c.id: (2, 0.0),
    }
    by_sortie = latest_relabels(session, sortie_ids=[first])
    assert {k: r.revision for k, r in by_sortie.items()} == {a.id: 3, b.id: 1}
    both = latest_relabels(session, sortie_ids=[first, second])
    assert set(both) == {a.id, b.id, c.id}
    assert latest_relabels(session, step_ids=[]) == {}
    assert latest_relabels(session, sortie_ids=[second + 1]) == {}
    assert latest_relabel(session, a.id) == by_steps[a.id]
    neither_or_both = "latest_relabels takes step_ids or sortie_ids, one of the two"
    for wrong in ({}, {"step_ids": [a.id], "sortie_ids": [first]}):
        with raises_exactly(TypeError, neither_or_both):
            latest_relabels(session, **wrong)
