"""A simulated sortie recorded into a test store, for the tests that fly the loop by hand
(hot-swap, online mode): the novice in a swappable slot, a store sink, one media thread."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from core.model.checkpoint import load_checkpoint
from core.runner import Episode, LoopObserver, PolicySlot, fly_episode, sim_rig
from core.runner.interfaces import Decider
from core.sim import RiverConfig, RiverEnv
from server.sorties.store_sink import StoreSink
from storage.fleet import get_or_create_vehicle
from storage.frames import FrameStore
from storage.recorder import SortieRecorder
from tests.server.worker.conftest import NOVICE, Store

IC_SEED = 0


@dataclass
class SimSortie:
    env: RiverEnv  # reset when ``fly`` builds the rig (a decider may plan on it before)
    slot: PolicySlot  # the novice, where promotions swap in
    sortie_id: int
    sink: StoreSink

    def fly(
        self, decider: Decider, observers: Sequence[LoopObserver] = (), *, max_steps: int
    ) -> Episode:
        """Fly this sortie from its IC for up to ``max_steps`` steps, recording through its
        sink."""
        rig = sim_rig(self.env, decider, ic_seed=IC_SEED)
        return fly_episode(
            rig, self.slot, sink=self.sink, observers=[self.sink, *observers], max_steps=max_steps
        )


@contextmanager
def sim_sortie(store: Store, tmp_path: Path, vehicle_name: str) -> Iterator[SimSortie]:
    """An open sortie on medium river 3 (IC 0) flown by the novice from ``store``."""
    net, _ = load_checkpoint(NOVICE)
    env = RiverEnv(RiverConfig(preset="medium", river_seed=3))
    frames = FrameStore(tmp_path / "frames")
    recorder = SortieRecorder(store.engine, frames)
    with store.sessions() as s:
        vehicle_id = get_or_create_vehicle(s, name=vehicle_name, kind="sim").id
    sortie_id = recorder.start_sortie(vehicle_id=vehicle_id, start_checkpoint_id=store.novice_id)
    media = ThreadPoolExecutor(max_workers=1)
    try:
        sink = StoreSink(recorder, frames, sortie_id, frame_width=64, executor=media)
        yield SimSortie(env, PolicySlot(net, store.novice_id), sortie_id, sink)
    finally:
        media.shutdown()
