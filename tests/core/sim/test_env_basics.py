"""Spaces, observations, rendering and determinism of RiverEnv."""

from __future__ import annotations

from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from core.actions import NOOP
from core.perception import patchify_mask
from core.sim import InitialCondition, RiverConfig, RiverEnv


def _random_actions(n: int, seed: int) -> list[tuple[int, ...]]:
    rng = np.random.default_rng(seed)
    # Mostly forward with random other branches, so episodes last a while.
    out = []
    for _ in range(n):
        a = rng.integers(0, 3, size=4)
        if rng.random() < 0.6:
            a = np.array([1, 1, 0, 1])
        out.append(tuple(int(v) for v in a))
    return out


def test_spaces_and_observation(make_env) -> None:
    env = make_env()
    assert env.action_space == gym.spaces.MultiDiscrete([3, 3, 3, 3])
    assert env.observation_space == gym.spaces.MultiBinary(256)
    obs, info = env.reset(seed=0)
    assert obs.shape == (256,) and obs.dtype == np.int8
    assert set(np.unique(obs).tolist()) <= {0, 1}
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, patchify_mask(env.observed_mask()).reshape(-1))
    for key in (
        "end_reason",
        "pose",
        "segment",
        "segments_covered",
        "n_segments",
        "coverage",
        "effective_action",
        "step",
        "ic",
    ):
        assert key in info
    assert info["end_reason"] is None and info["step"] == 0 and info["effective_action"] == NOOP
    assert isinstance(info["ic"], InitialCondition)
    assert len(info["pose"]) == 4


def test_view_has_sky_on_top_and_water_ahead(make_env) -> None:
    env = make_env()
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    mask = env.render_mask()
    assert mask.shape == (128, 128) and mask.dtype == np.float32
    assert mask[:20].sum() == 0  # above the horizon: sky, never water
    assert mask[-10:, 54:74].mean() == 1.0  # centred over the river, looking along it
    rgb = env.render_rgb()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    top = rgb[:40].reshape(-1, 3).mean(axis=0)
    assert top[2] > top[0] + 40  # the sky is blue
    assert env.render().shape == (480, 640, 3)
    assert env.render_rgb(size=(128, 128)).shape == (128, 128, 3)


def test_bridge_ahead_shows_up_in_mask_and_rgb(make_env) -> None:
    env = make_env()
    bridge = env.river.bridges[0]
    # Below the deck, looking along the river at it: the deck hides the water behind it.
    ic = InitialCondition.on_river(env.river, bridge.s_m - 12.0, z_m=bridge.z_bottom_m - 3.0)
    env.reset(options={"ic": ic})
    deck = env.deck_mask()
    assert deck.sum() > 100
    assert env.render_mask()[deck].sum() == 0
    rgb = env.render_rgb(size=(128, 128))
    grey = np.abs(rgb[deck].astype(int) - rgb[deck].mean(axis=1, keepdims=True)).max(axis=1)
    assert np.median(grey) < 12  # concrete, not blue water or green grass


def test_same_seeds_same_trajectory_bit_for_bit(medium_river) -> None:
    runs: list[list[tuple[Any, ...]]] = []
    for _ in range(2):
        env = RiverEnv(RiverConfig(preset="medium", river_seed=0))  # its own river each time
        obs, info = env.reset(seed=7)
        trace: list[tuple[Any, ...]] = [
            (obs, info["pose"], env.render_mask(), env.render_rgb(size=(64, 48)))
        ]
        for a in _random_actions(60, 1):
            obs, r, te, tr, info = env.step(a)
            trace.append((obs, info["pose"], env.render_mask(), r))
            if te or tr:
                break
        runs.append(trace)
    assert len(runs[0]) == len(runs[1]) > 5
    for (o1, p1, m1, x1), (o2, p2, m2, x2) in zip(*runs, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert p1 == p2
        np.testing.assert_array_equal(m1, m2)
        np.testing.assert_array_equal(x1, x2)


def test_reset_seed_reproduces_the_initial_condition(make_env) -> None:
    env = make_env()
    _, a = env.reset(seed=11)
    _, b = env.reset(seed=12)
    _, c = env.reset(seed=11)
    assert a["ic"] == c["ic"] and a["ic"] != b["ic"]


def test_random_spawns_lie_inside_the_corridor(make_env) -> None:
    env = make_env()
    for seed in range(30):
        _, info = env.reset(seed=seed)
        assert abs(info["lateral_m"]) <= env.river.width_at(info["s_m"]) / 2
        lo, hi = env.config.spawn_altitude_m
        assert lo <= info["pose"][2] <= hi
        assert abs(info["yaw_error_rad"]) <= np.radians(env.config.spawn_yaw_deg) + 1e-6


def test_list_of_initial_conditions_picked_by_index(medium_river) -> None:
    ics = (
        InitialCondition.on_river(medium_river, 50.0, z_m=6.0),
        InitialCondition.on_river(medium_river, 200.0, z_m=9.0),
    )
    env = RiverEnv(preset="medium", river_seed=0, initial_conditions=ics, river=medium_river)
    _, info = env.reset(options={"ic_index": 1})
    assert info["ic"] == ics[1]
    assert info["pose"] == tuple(ics[1].pose)


def test_gymnasium_registration_and_kwargs() -> None:
    import core.sim  # noqa: F401  (registers the id)

    env = gym.make("spar/River-v0", preset="easy", river_seed=2)
    assert env.unwrapped.config.preset == "easy"  # type: ignore[attr-defined]
    assert env.unwrapped.config.river_seed == 2  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=0)
    assert obs.shape == (256,)
    env.close()


def test_mask_lines_up_with_the_rgb_view(make_env) -> None:
    """The mask is the display view squeezed to 128x128, so the overlay fits the frame."""
    env = make_env()
    env.reset(options={"ic": InitialCondition.on_river(env.river, 150.0, lateral_m=3.0, z_m=9.0)})
    mask = env.render_mask() >= 0.5
    below_horizon = np.zeros_like(mask)
    below_horizon[int(np.argmax(mask.any(axis=1))) :] = True
    for size in ((128, 128), (640, 480)):
        rgb = env.render_rgb(size=size)
        small = cv2.resize(rgb, (128, 128), interpolation=cv2.INTER_AREA).astype(int)
        blue = small[..., 2] > small[..., 0] + 15  # water is blue; land green or brown
        agree = (blue == mask)[below_horizon].mean()
        assert agree > 0.97, (size, agree)


def test_random_flights_keep_the_invariants() -> None:
    from core.actions import ActionSwitches

    rng = np.random.default_rng(0)
    for preset, switches in (
        ("easy", ActionSwitches()),
        ("hard", ActionSwitches(block_backward=False, first_branch_wins=False)),
    ):
        env = RiverEnv(RiverConfig(preset=preset, river_seed=5, switches=switches, max_steps=60))
        for episode in range(4):
            obs, info = env.reset(seed=episode)
            total = 0.0
            while True:
                obs, reward, terminated, truncated, info = env.step(rng.integers(0, 3, size=4))
                total += float(reward)
                assert env.observation_space.contains(obs)
                assert reward in (0.0, 1.0)
                assert info["segments_covered"] == total
                assert 0 <= info["segment"] < info["n_segments"]
                assert (info["end_reason"] is not None) == (terminated or truncated)
                assert not (terminated and truncated)
                if terminated or truncated:
                    break
            assert info["step"] <= 60
