"""RiverEnv passes Gymnasium's environment checker without any warning."""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium.utils.env_checker import check_env

import core.sim  # noqa: F401  (registers spar/River-v0)


def test_check_env_passes_without_warnings(medium_river) -> None:
    env = gym.make(
        "spar/River-v0", preset="medium", river_seed=0, render_mode="rgb_array", river=medium_river
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    assert [str(w.message) for w in caught] == []
