"""PPO's pieces: GAE against a hand computation, a flown episode as PPO reads it."""

from __future__ import annotations

import numpy as np
import pytest

from core.end_reasons import EndReason
from core.learn.ppo import Trajectory, gae
from core.model import RiverNet
from core.runner import Unreviewed, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv


def test_gae_matches_a_hand_computation() -> None:
    rewards = np.array([1.0, 0.0, 1.0])
    values = np.array([0.5, 0.2, 0.1, 0.3])
    adv, ret = gae(rewards, values, terminated=True, gamma=0.9, lam=0.8)
    # delta_2 = 1 - 0.1; delta_1 = 0.9*0.1 - 0.2; delta_0 = 1 + 0.9*0.2 - 0.5; A = delta + 0.72 A'
    assert adv == pytest.approx([0.68 + 0.72 * (-0.11 + 0.72 * 0.9), -0.11 + 0.72 * 0.9, 0.9])
    assert ret == pytest.approx(adv + values[:3])
    adv_cut, _ = gae(rewards, values, terminated=False, gamma=0.9, lam=0.8)
    # A truncated episode bootstraps from V(s_T) = 0.3.
    assert adv_cut[2] == pytest.approx(1.0 + 0.9 * 0.3 - 0.1)
    with pytest.raises(ValueError, match="entries"):
        gae(rewards, values[:3], terminated=True, gamma=0.9, lam=0.8)


def test_a_flown_episode_becomes_a_trajectory_ending_in_its_final_observation() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=3, max_steps=12))
    net = RiverNet()
    episode = fly_episode(sim_rig(env, Unreviewed(), ic_seed=0), net, seed=0)
    trajectory = Trajectory.from_episode(episode)
    assert trajectory.length == episode.steps
    assert trajectory.obs.shape == (episode.steps + 1, 256)
    assert np.array_equal(trajectory.obs[-1], env.current_observation())
    assert [tuple(a) for a in trajectory.actions] == [s.executed_action for s in episode.history]
    assert trajectory.rewards.sum() == episode.total_reward
    assert trajectory.terminated == (episode.end_reason is not EndReason.MAX_STEP_REACHED)


def test_an_episode_stopped_before_its_end_is_refused() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=3))
    stopped = fly_episode(sim_rig(env, Unreviewed(), ic_seed=0), RiverNet(), max_steps=1)
    assert stopped.end_reason is None
    with pytest.raises(ValueError, match="whole episodes"):
        Trajectory.from_episode(stopped)
