"""A queried step is durable, with its query, before the vehicle flies the answer: the
store sink commits the step row (query columns included) in the one transaction the
vehicle's command waits for."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

from sqlalchemy import text

from core.actions import Action
from core.overseer import OverseerConfig, ScriptedOverseer
from core.queries import QueryPlanner, QuerySettings
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.runner.types import Execution
from core.sim import RiverConfig, RiverEnv
from server.sorties.queries import asking
from server.sorties.store_sink import StoreSink
from storage.db import make_engine, make_sessionmaker
from storage.fleet import get_or_create_vehicle
from storage.frames import FrameStore
from storage.migrate import upgrade
from storage.recorder import SortieRecorder
from tests.core.runner.policies import forward_net


class CheckingVehicle:
    """The simulator, but each command first reads the store: is its step committed?"""

    def __init__(self, inner: Any, engine: Any, sortie_id: int) -> None:
        self.inner, self.engine, self.sortie_id = inner, engine, sortie_id
        self.seen: list[tuple[int, str | None, float | None]] = []

    def execute(self, action: Action) -> Execution:
        with self.engine.connect() as conn:  # another connection: only committed rows
            row = conn.execute(
                text(
                    "SELECT t, query_answer, query_probability FROM steps"
                    " WHERE sortie_id = :s ORDER BY t DESC LIMIT 1"
                ),
                {"s": self.sortie_id},
            ).one()
        self.seen.append((int(row[0]), row[1], row[2]))
        return self.inner.execute(action)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def test_the_query_is_committed_with_its_step_before_the_vehicle_moves(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'spar.db'}")
    upgrade(engine)
    frames = FrameStore(tmp_path / "frames")
    recorder = SortieRecorder(engine, frames)
    with make_sessionmaker(engine)() as s:
        vehicle_id = get_or_create_vehicle(s, name="sim", kind="sim").id
    sortie_id = recorder.start_sortie(vehicle_id=vehicle_id)
    env = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=24))
    planner = QueryPlanner(QuerySettings(rule="Q1", label_budget=100, min_gap=2), seed=0)
    rig = asking(
        sim_rig(env, ScriptedDecider(ScriptedOverseer(OverseerConfig(), seed=0), env), ic_seed=0),
        planner,
    )
    checking = CheckingVehicle(rig.vehicle, engine, sortie_id)
    rig = replace(rig, vehicle=checking)
    with ThreadPoolExecutor(max_workers=1) as media:
        sink = StoreSink(recorder, frames, sortie_id, frame_width=64, executor=media)
        episode = fly_episode(rig, forward_net(), sink=sink, observers=[sink], seed=0)
    demos = [t for t, s in enumerate(episode.history) if s.demonstrated]
    assert demos and planner.answered == len(demos)
    # Every command came after its own step was committed, the queried ones with their query.
    assert [t for t, _a, _p in checking.seen] == list(range(len(checking.seen)))
    for t, answer, probability in checking.seen:
        assert (answer == "demonstrated") == (t in demos)
        assert probability == (0.25 if t in demos else None)
    engine.dispose()
