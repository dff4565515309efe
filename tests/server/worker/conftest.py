"""Worker fixtures: a migrated store (SQLite and PostgreSQL) holding the shipped novice as
the active checkpoint and a few recorded sorties with interventions."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from core.learn.gate_settings import GateSettings
from core.model.checkpoint import load_checkpoint
from server.worker import Worker, WorkerSettings
from storage.checkpoints import promote, register_candidate
from storage.db import make_sessionmaker
from storage.fleet import get_or_create_sim_scenario
from storage.recorder import SortieRecorder
from tests.storage import conftest as store_fixtures
from tests.storage.conftest import World
from tests.storage.rollouts import record_rollout, synthetic_rollout

# The store's fixtures (both backends, the throwaway PostgreSQL cluster), shared as is.
pg_cluster = store_fixtures.pg_cluster
pg_template = store_fixtures.pg_template
sqlite_template = store_fixtures.sqlite_template
backend = store_fixtures.backend
db_url = store_fixtures.db_url
engine = store_fixtures.engine
session = store_fixtures.session
world = store_fixtures.world

NOVICE = Path(__file__).resolve().parents[3] / "core" / "model" / "novice" / "novice.pt"
TRAIN_RIVER = 900  # a gate river: the gate must fly other rivers for this store
# One river, two ICs: the gate's real code path at test speed (its verdict says little:
# the product's gate is FULL_GATE, judged in tests/core/learn/test_validation_gate.py).
SMALL_GATE = GateSettings(n_rivers=1, ics_per_river=2, shadow_sorties=2)
# One episode and no floor: one pair is no evidence and nothing is below a zero floor, so
# the simulated checks cannot fail; the verdict is the structural checks' (for tests of
# what happens after a pass).
PASSING_GATE = GateSettings(n_rivers=1, ics_per_river=1, shadow_sorties=2, relative_floor=0.0)


@dataclass(frozen=True)
class Store:
    """A store ready for retraining: the novice active, sorties to train on and to shadow."""

    url: str
    engine: Engine
    sessions: sessionmaker[Session]
    data_dir: Path
    novice_id: int
    trained: list[int]  # sorties a job trains on (river TRAIN_RIVER)
    others: list[int]  # later sorties, not trained on: the shadow set


def make_worker(store: Store, name: str = "w-test", lease_s: float = 5.0) -> Worker:
    settings = WorkerSettings(
        name=name, lease_s=lease_s, heartbeat_s=lease_s / 10, poll_s=0.05, gate=SMALL_GATE
    )
    return Worker(store.engine, store.data_dir, settings)


@pytest.fixture
def store(db_url: str, engine: Engine, session: Session, world: World, tmp_path: Path) -> Store:
    _, meta = load_checkpoint(NOVICE)
    assert meta.sha256 is not None
    novice = register_candidate(  # in the database, as the server's bootstrap stores it
        session, method="novice", config={}, sha256=meta.sha256, data=NOVICE.read_bytes()
    )
    promote(session, novice.id)
    recorder = SortieRecorder(engine)
    scenario = get_or_create_sim_scenario(session, preset="medium", river_seed=TRAIN_RIVER)
    trained = [
        record_rollout(
            recorder,
            synthetic_rollout(seed=s, n_steps=40),
            vehicle_id=world.vehicle_id,
            scenario_id=scenario.id,
        )
        for s in (1, 2)
    ]
    others = [
        record_rollout(recorder, synthetic_rollout(seed=s, n_steps=30), vehicle_id=world.vehicle_id)
        for s in (3, 4)
    ]
    return Store(
        db_url, engine, make_sessionmaker(engine), tmp_path / "data", novice.id, trained, others
    )
