from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError

from core.actions import action_to_index
from core.end_reasons import EndReason
from storage.checkpoints import register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.errors import InvalidRecordError, SortieClosedError, UnknownSortieError
from storage.frames import FrameStore
from storage.models import DecisionSource, Sortie, Step
from storage.models.base import utcnow
from storage.recorder import (
    GeoPosition,
    Pose,
    QueryRecord,
    SortieRecorder,
    StepRecord,
    step_row,
)
from tests.exact import raises_exactly
from tests.storage.rollouts import synthetic_rollout


def _step(t: int = 0, **overrides) -> StepRecord:
    values: dict[str, Any] = dict(
        t=t,
        obs=np.zeros(256, dtype=np.uint8),
        agent_action=(1, 1, 0, 1),
        executed_action=(1, 1, 0, 1),
        intervened=False,
    )
    values.update(overrides)
    return StepRecord(**values)


def _count_steps(engine) -> int:
    with engine.connect() as conn:
        return int(conn.execute(select(func.count()).select_from(Step)).scalar_one())


def test_a_recorded_step_is_visible_to_another_connection_when_record_step_returns(
    engine, db_url, world
):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
    other = make_engine(db_url)  # a separate engine: a separate connection pool
    try:
        for t in range(3):
            step_id = recorder.record_step(sortie, _step(t))
            with other.connect() as conn:
                stored_t = conn.execute(select(Step.t).where(Step.id == step_id)).scalar_one()
            assert stored_t == t
    finally:
        other.dispose()


def test_steps_keep_every_recorded_field(engine, session, world):
    recorder = SortieRecorder(engine)
    rollout = synthetic_rollout(seed=1, n_steps=8)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id, ic_seed=7)
    for rec in rollout.records:
        recorder.record_step(sortie, rec)
    recorder.end_sortie(sortie, end_reason=EndReason.SUCCESS, final_obs=rollout.final_obs)
    stored = session.scalars(select(Step).where(Step.sortie_id == sortie).order_by(Step.t)).all()
    assert len(stored) == 8
    rec, row = rollout.records[1], stored[1]
    assert row.intervened and rec.intervened
    assert rec.branch_probs is not None
    assert row.branch_probs == pytest.approx(list(rec.branch_probs))
    assert row.agent_logp == pytest.approx(rec.agent_logp)
    assert row.estimated_reward == pytest.approx(rec.estimated_reward)
    s = session.get(Sortie, sortie)
    assert s.end_reason is EndReason.SUCCESS and s.ended_at is not None and s.ic_seed == 7
    assert s.ended_at.tzinfo is not None


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"agent_action": (1, 1, 3, 1)}, "agent action is outside the action space"),
        ({"agent_action": (1, 1, 1)}, "outside the action space"),
        ({"human_action": (0, 0, 0, 9), "intervened": True}, "human action is outside"),
        ({"intervened": True}, "needs the human action"),
        ({"executed_action": (0, 1, 1, 1)}, "executed action must be the agent's"),
        (
            {"intervened": True, "human_action": (0, 1, 1, 1)},
            "executed action must be the human's",
        ),
        ({"obs": np.full(256, 2)}, "0/1 bits"),
        ({"obs": np.zeros(255)}, "shape"),
        ({"branch_probs": [0.5] * 11}, "12 numbers"),
        ({"agent_logp": float("nan")}, "finite"),
        ({"t": -1}, "t must be >= 0"),
    ],
)
def test_bad_steps_are_refused_and_nothing_is_written(engine, world, overrides, message):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    with pytest.raises(InvalidRecordError, match=message):
        recorder.record_step(sortie, _step(**overrides))
    assert _count_steps(engine) == 0


def test_a_step_for_an_unknown_sortie_is_refused(engine, world):
    with pytest.raises(UnknownSortieError, match="sortie 999 does not exist"):
        SortieRecorder(engine).record_step(999, _step())
    assert _count_steps(engine) == 0


def test_a_duplicate_step_index_is_refused_and_the_first_kept(engine, world):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    recorder.record_step(sortie, _step(0))
    with pytest.raises(InvalidRecordError, match="already recorded"):
        recorder.record_step(
            sortie, _step(0, agent_action=(0, 1, 1, 1), executed_action=(0, 1, 1, 1))
        )
    with engine.connect() as conn:
        assert conn.execute(select(Step.agent_action)).scalars().all() == [
            action_to_index((1, 1, 0, 1))
        ]


def test_a_batch_is_all_or_nothing(engine, world):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    with pytest.raises(InvalidRecordError):
        recorder.record_steps(sortie, [_step(0), _step(1), _step(1)])
    assert _count_steps(engine) == 0
    assert len(recorder.record_steps(sortie, [_step(0), _step(1)])) == 2
    assert recorder.record_steps(sortie, []) == []
    with pytest.raises(InvalidRecordError, match="2 steps but 1 masks"):
        recorder.record_steps(sortie, [_step(2), _step(3)], masks=[None])
    assert _count_steps(engine) == 2


def test_an_ended_sortie_takes_no_more_steps(engine, world):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    recorder.record_step(sortie, _step(0))
    recorder.end_sortie(sortie, end_reason=EndReason.COLLISION)
    with pytest.raises(SortieClosedError):
        recorder.record_step(sortie, _step(1))
    with pytest.raises(SortieClosedError):
        recorder.end_sortie(sortie, end_reason=EndReason.SUCCESS)
    assert _count_steps(engine) == 1


def test_a_sortie_for_an_unknown_vehicle_is_refused(engine, world):
    with pytest.raises(InvalidRecordError, match="does not exist"):
        SortieRecorder(engine).start_sortie(vehicle_id=12345)


def test_frames_are_stored_beside_the_step_and_read_back(engine, session, world, tmp_path):
    frames = FrameStore(tmp_path / "frames")
    recorder = SortieRecorder(engine, frames)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    mask = (rng.random((128, 128)) > 0.5).astype(np.float32)
    step_id = recorder.record_step(sortie, _step(0), rgb=rgb, mask=mask)
    row = session.get(Step, step_id)
    np.testing.assert_array_equal(frames.get_rgb(row.rgb_frame), rgb)
    np.testing.assert_array_equal(frames.get_mask(row.mask_frame), mask)
    assert frames.path_of(row.rgb_frame).is_file()


def test_the_database_enforces_foreign_keys_itself(engine, world):
    row = step_row(4242, _step(0))  # a sortie that does not exist, written around the recorder
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(insert(Step).values(**row))
    assert _count_steps(engine) == 0


def test_every_field_of_a_step_and_a_sortie_is_stored_as_given(engine, session, world, db_url):
    # Read back through another engine: only what was committed counts.
    ckpt = register_candidate(session, method="spar-h", config={}, sha256="e" * 64, path="e.pt")
    recorder = SortieRecorder(engine)
    started = datetime(2026, 12, 1, 9, 30, tzinfo=UTC)
    sortie = recorder.start_sortie(
        vehicle_id=world.vehicle_id,
        scenario_id=world.scenario_id,
        start_checkpoint_id=ckpt.id,
        overseer_id=world.overseer.id,
        ic_seed=11,
        config={"gate": "veto"},
        started_at=started,
        notes="windy",
    )
    obs = (np.arange(256) % 3 == 0).astype(np.uint8)
    probs = [0.2, 0.3, 0.5] * 4
    record = _step(
        5,
        obs=obs,
        agent_action=(0, 1, 2, 1),
        human_action=(2, 1, 0, 1),
        executed_action=(2, 1, 0, 1),
        intervened=True,
        branch_probs=probs,
        agent_logp=-1.25,
        label=-1.0,
        true_reward=1.0,
        estimated_reward=0.75,
        pose=Pose(1.0, 2.0, 3.0, 0.5),
        geo=GeoPosition(45.5, 7.25, 310.0),
        checkpoint_id=ckpt.id,
        decided_by_id=world.overseer.id,
        decision_source="human",
        decision_latency_ms=120.0,
        done=True,
        end_reason="Collision",
        excluded=True,
        query=QueryRecord(
            rule="Q1", score=0.5, probability=0.125, answer="skipped", latency_ms=3.0
        ),
    )
    before = utcnow()
    step_id = recorder.record_step(sortie, record)
    ended = datetime(2026, 12, 1, 9, 45, tzinfo=UTC)
    final = np.ones(256, dtype=np.uint8)
    recorder.end_sortie(sortie, end_reason=EndReason.COLLISION, final_obs=final, ended_at=ended)
    other = make_engine(db_url)
    try:
        with make_sessionmaker(other)() as fresh:
            row = fresh.get(Step, step_id)
            s = fresh.get(Sortie, sortie)
    finally:
        other.dispose()
    assert row is not None and s is not None
    got = {c: getattr(row, c) for c in Step.__table__.columns.keys()}  # noqa: SIM118
    assert got.pop("recorded_at") >= before
    assert got == {
        "id": step_id,
        "sortie_id": sortie,
        "t": 5,
        "obs_bits": np.packbits(obs).tobytes(),
        "rgb_frame": None,
        "mask_frame": None,
        "x_m": 1.0,
        "y_m": 2.0,
        "z_m": 3.0,
        "yaw_rad": 0.5,
        "lat_deg": 45.5,
        "lon_deg": 7.25,
        "alt_m": 310.0,
        "agent_action": action_to_index((0, 1, 2, 1)),
        "human_action": action_to_index((2, 1, 0, 1)),
        "executed_action": action_to_index((2, 1, 0, 1)),
        "branch_probs": pytest.approx(probs),
        "agent_logp": -1.25,
        "intervened": True,
        "label": -1.0,
        "true_reward": 1.0,
        "estimated_reward": 0.75,
        "checkpoint_id": ckpt.id,
        "decided_by_id": world.overseer.id,
        "decision_source": DecisionSource.HUMAN,
        "decision_latency_ms": 120.0,
        "done": True,
        "end_reason": EndReason.COLLISION,
        "excluded": True,
        "query_rule": "Q1",
        "query_score": 0.5,
        "query_probability": 0.125,
        "query_answer": "skipped",
        "query_latency_ms": 3.0,
    }
    assert (s.vehicle_id, s.scenario_id, s.start_checkpoint_id, s.overseer_id) == (
        world.vehicle_id,
        world.scenario_id,
        ckpt.id,
        world.overseer.id,
    )
    assert (s.ic_seed, s.config, s.started_at, s.notes) == (11, {"gate": "veto"}, started, "windy")
    assert (s.ended_at, s.end_reason, s.final_obs_bits) == (
        ended,
        EndReason.COLLISION,
        np.packbits(final).tobytes(),
    )


def test_recorder_refusals_say_exactly_why(engine, world, tmp_path):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    cases = [
        (_step(-1), "step index t must be >= 0, got -1"),
        (_step(2, intervened=True), "step t=2: an intervened step needs the human action"),
        (
            _step(2, executed_action=(0, 1, 1, 1)),
            "step t=2: the executed action must be the agent's (a^e = a^h if m else a^a)",
        ),
        (
            _step(2, intervened=True, human_action=(0, 1, 1, 1)),
            "step t=2: the executed action must be the human's (a^e = a^h if m else a^a)",
        ),
    ]
    for record, message in cases:
        with raises_exactly(InvalidRecordError, message):
            recorder.record_step(sortie, record)
        with raises_exactly(InvalidRecordError, message):
            recorder.record_steps(sortie, [_step(0), record])
    recorder.record_step(sortie, _step(0))
    duplicate = f"step refused for sortie {sortie}: a step with this t is already recorded"
    with raises_exactly(InvalidRecordError, duplicate):
        recorder.record_step(sortie, _step(0))
    with raises_exactly(InvalidRecordError, duplicate):
        recorder.record_steps(sortie, [_step(1), _step(0)])
    with raises_exactly(
        InvalidRecordError,
        f"step refused for sortie {sortie}: it references a checkpoint or user that does not exist",
    ):
        recorder.record_step(sortie, _step(1, checkpoint_id=999))
    with raises_exactly(
        InvalidRecordError, "frames were given but this recorder has no frame store"
    ):
        recorder.record_step(sortie, _step(1), mask=np.zeros((4, 4), dtype=np.float32))
    with raises_exactly(InvalidRecordError, "1 steps but 2 rgbs"):
        recorder.record_steps(sortie, [_step(1)], rgbs=[None, None])
    with raises_exactly(UnknownSortieError, "sortie 999 does not exist"):
        recorder.record_steps(999, [_step(0)])
    with raises_exactly(UnknownSortieError, "sortie 999 does not exist"):
        recorder.end_sortie(999, end_reason=None)
    with pytest.raises(
        InvalidRecordError,
        match=r"^sortie refused: vehicle, scenario, checkpoint or overseer does not exist \(.+\)$",
    ):
        recorder.start_sortie(vehicle_id=world.vehicle_id, overseer_id=4242)
    recorder.end_sortie(sortie, end_reason=None)
    closed = f"sortie {sortie} has ended; it takes no more steps"
    with raises_exactly(SortieClosedError, closed):
        recorder.record_step(sortie, _step(1))
    with raises_exactly(SortieClosedError, closed):
        recorder.record_steps(sortie, [_step(1)])
    assert _count_steps(engine) == 1


def test_batched_steps_get_their_frames_and_ids_in_order(engine, session, world, tmp_path):
    frames = FrameStore(tmp_path / "frames")
    recorder = SortieRecorder(engine, frames)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    rng = np.random.default_rng(3)
    rgbs = [rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), None]
    masks = [None, (rng.random((8, 8)) > 0.5).astype(np.float32)]
    ids = recorder.record_steps(sortie, [_step(0), _step(1)], rgbs=rgbs, masks=masks)
    rows = [session.get(Step, i) for i in ids]
    assert [r.t for r in rows] == [0, 1]
    assert rows[0].mask_frame is None and rows[1].rgb_frame is None
    np.testing.assert_array_equal(frames.get_rgb(rows[0].rgb_frame), rgbs[0])
    np.testing.assert_array_equal(frames.get_mask(rows[1].mask_frame), masks[1])
    only_rgb = recorder.record_step(sortie, _step(2), rgb=rgbs[0])
    assert session.get(Step, only_rgb).rgb_frame == rows[0].rgb_frame


def test_a_row_that_slips_past_validation_is_refused_by_the_database_with_its_reason(
    engine, world, monkeypatch
):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    real_step_row = step_row

    def unchecked(sortie_id, step):
        return {**real_step_row(sortie_id, step), "t": -1}  # as if validation had a hole

    monkeypatch.setattr("storage.recorder.step_row", unchecked)
    with pytest.raises(
        InvalidRecordError, match=rf"^step refused for sortie {sortie}: .*t_non_negative"
    ):
        recorder.record_step(sortie, _step(0))
    assert _count_steps(engine) == 0


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"pose": Pose(float("nan"), 0.0, 0.0, 0.0)}, "x_m"),
        ({"pose": Pose(0.0, float("nan"), 0.0, 0.0)}, "y_m"),
        ({"pose": Pose(0.0, 0.0, float("nan"), 0.0)}, "z_m"),
        ({"pose": Pose(0.0, 0.0, 0.0, float("nan"))}, "yaw_rad"),
        ({"geo": GeoPosition(float("nan"), 0.0, 0.0)}, "lat_deg"),
        ({"geo": GeoPosition(0.0, float("nan"), 0.0)}, "lon_deg"),
        ({"geo": GeoPosition(0.0, 0.0, float("nan"))}, "alt_m"),
        ({"agent_logp": float("nan")}, "agent_logp"),
        ({"label": float("nan")}, "label"),
        ({"true_reward": float("nan")}, "true_reward"),
        ({"estimated_reward": float("nan")}, "estimated_reward"),
        ({"decision_latency_ms": float("nan")}, "decision_latency_ms"),
    ],
)
def test_a_non_finite_number_is_refused_naming_its_field(engine, world, overrides, field):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    with raises_exactly(InvalidRecordError, f"{field} must be finite, got nan"):
        recorder.record_step(sortie, _step(0, **overrides))
    with pytest.raises(InvalidRecordError, match=r"^executed action is outside the action space: "):
        recorder.record_step(sortie, _step(0, executed_action=(1, 1, 1, 7)))
    with raises_exactly(UnknownSortieError, "sortie 4242 does not exist"):
        recorder.record_step(4242, _step(0))
    assert _count_steps(engine) == 0
