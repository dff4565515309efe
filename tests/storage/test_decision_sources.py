"""Migration 0003: the scripted overseer is a decision source of its own, on both backends."""

from __future__ import annotations

import numpy as np
import pytest
from alembic import command
from sqlalchemy import insert, inspect, text
from sqlalchemy.exc import IntegrityError

from storage.db import make_engine, make_sessionmaker
from storage.fleet import get_or_create_sim_scenario, get_or_create_vehicle
from storage.migrate import alembic_config, current_revision, upgrade
from storage.models import DecisionSource, Step
from storage.recorder import SortieRecorder, StepRecord, step_row


def _step(t: int, source: DecisionSource) -> StepRecord:
    return StepRecord(
        t=t,
        obs=np.zeros(256, dtype=np.uint8),
        agent_action=(1, 1, 0, 1),
        executed_action=(1, 1, 0, 1),
        intervened=False,
        decision_source=source,
    )


def _open_sortie(engine) -> tuple[SortieRecorder, int]:
    with make_sessionmaker(engine)() as session:
        vehicle = get_or_create_vehicle(session, name="sim-1")
        scenario = get_or_create_sim_scenario(session, preset="easy", river_seed=1)
    recorder = SortieRecorder(engine)
    return recorder, recorder.start_sortie(vehicle_id=vehicle.id, scenario_id=scenario.id)


def test_scripted_steps_are_stored_once_migrated(db_url):
    engine = make_engine(db_url)
    try:
        recorder, sortie = _open_sortie(engine)
        recorder.record_step(sortie, _step(0, DecisionSource.SCRIPTED))
        recorder.record_step(sortie, _step(1, DecisionSource.HUMAN))
        with engine.connect() as conn:
            rows = conn.execute(text("SELECT decision_source FROM steps ORDER BY t")).all()
        assert [r[0] for r in rows] == ["scripted", "human"]
        with engine.begin() as conn, pytest.raises(IntegrityError):
            conn.execute(
                text(
                    "INSERT INTO steps (sortie_id, t, obs_bits, agent_action, executed_action,"
                    " agent_logp, intervened, label, done, excluded, recorded_at,"
                    " decision_source) VALUES (:s, 9, :b, 41, 41, 0, false, 0, false, false,"
                    " CURRENT_TIMESTAMP, 'robot')"
                ),
                {"s": sortie, "b": bytes(32)},
            )
    finally:
        engine.dispose()


def _record_at_old_schema(engine, sortie: int, step: StepRecord) -> None:
    """A step as the recorder writes it, in the columns a 0002 store has (the recorder's own
    statement names the columns of the current schema: queries, 0007)."""
    columns = {c["name"] for c in inspect(engine).get_columns("steps")}
    row = {k: v for k, v in step_row(sortie, step).items() if k in columns}
    with engine.begin() as conn:
        conn.execute(insert(Step).values(**row))


def test_upgrade_from_0002_keeps_steps_and_admits_scripted(empty_db_url):
    engine = make_engine(empty_db_url)
    try:
        upgrade(engine, "0002")
        recorder, sortie = _open_sortie(engine)
        _record_at_old_schema(engine, sortie, _step(0, DecisionSource.HUMAN))
        with pytest.raises(IntegrityError):
            _record_at_old_schema(engine, sortie, _step(1, DecisionSource.SCRIPTED))
        assert upgrade(engine) == current_revision(engine) != "0002"
        recorder = SortieRecorder(engine)  # new statements against the widened schema
        recorder.record_step(sortie, _step(1, DecisionSource.SCRIPTED))
        with engine.connect() as conn:
            sources = conn.execute(text("SELECT decision_source FROM steps ORDER BY t")).all()
            if engine.dialect.name == "sqlite":
                assert conn.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
        assert [s[0] for s in sources] == ["human", "scripted"]
    finally:
        engine.dispose()


def test_downgrade_below_0003_is_refused_while_scripted_steps_exist(db_url):
    engine = make_engine(db_url)
    try:
        recorder, sortie = _open_sortie(engine)
        recorder.record_step(sortie, _step(0, DecisionSource.SCRIPTED))
        cfg = alembic_config(engine)
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            with pytest.raises(RuntimeError, match="scripted overseer"):
                command.downgrade(cfg, "0002")
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM steps")).scalar_one() == 1
    finally:
        engine.dispose()
