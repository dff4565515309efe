"""A simulated sortie recorded through the store rebuilds the runner's in-memory buffer."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select

from core.buffer import HitlBuffer
from storage.dataset import build_buffer
from storage.frames import FrameStore
from storage.models import Sortie, Step
from storage.recorder import SortieRecorder
from tests.storage.rollouts import record_rollout, sim_rollout
from tests.storage.test_dataset import assert_same_buffer


def test_simulated_sorties_round_trip_through_the_store(engine, session, world, tmp_path):
    frames = FrameStore(tmp_path / "frames")
    recorder = SortieRecorder(engine, frames)
    rollouts = [sim_rollout(ic_seed=seed, max_steps=40) for seed in (1, 2)]
    ids = [
        record_rollout(recorder, r, vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
        for r in rollouts
    ]
    in_memory = HitlBuffer()
    for r in rollouts:
        in_memory.append_episode(r.steps)
    assert in_memory.n_interventions > 0 and in_memory.n_preferences > 0

    assert_same_buffer(build_buffer(session, ids), in_memory)

    # The frames and the pose beside each step come back too.
    rollout, sortie_id = rollouts[0], ids[0]
    rows = session.scalars(select(Step).where(Step.sortie_id == sortie_id).order_by(Step.t)).all()
    for i, row in enumerate(rows):
        np.testing.assert_array_equal(frames.get_rgb(row.rgb_frame), rollout.rgbs[i])
        np.testing.assert_array_equal(frames.get_mask(row.mask_frame), rollout.masks[i])
        pose = rollout.records[i].pose
        assert pose is not None
        assert (row.x_m, row.y_m, row.z_m, row.yaw_rad) == (
            pose.x_m,
            pose.y_m,
            pose.z_m,
            pose.yaw_rad,
        )
    sortie = session.get(Sortie, sortie_id)
    assert sortie.end_reason == rollout.end_reason
    assert sortie.final_obs_bits is not None
