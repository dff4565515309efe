"""Every end reason is reached by a constructed initial condition and action sequence."""

from __future__ import annotations

import numpy as np
import pytest

from core.end_reasons import EndReason
from core.sim import InitialCondition, RiverEnv

FORWARD = (1, 1, 0, 1)
UP = (0, 1, 1, 1)
YAW_LEFT = (1, 0, 1, 1)
SLIDE_LEFT = (1, 1, 1, 0)
HOLD = (1, 1, 1, 1)


def _fly(env: RiverEnv, action: tuple[int, ...], limit: int) -> tuple[list[dict], bool, bool]:
    infos = []
    for _ in range(limit):
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos, terminated, truncated
    raise AssertionError(f"no ending within {limit} steps; last info {infos[-1]}")


def test_collision_flying_into_a_bridge_deck(make_env) -> None:
    env = make_env(idle_limit=100)
    bridge = env.river.bridges[0]
    deck_z = (bridge.z_bottom_m + bridge.z_top_m) / 2
    env.reset(options={"ic": InitialCondition.on_river(env.river, bridge.s_m - 10.0, z_m=deck_z)})
    infos, terminated, truncated = _fly(env, FORWARD, 20)
    assert infos[-1]["end_reason"] is EndReason.COLLISION
    assert terminated and not truncated
    assert 5 <= len(infos) <= 10


def test_flying_under_the_deck_is_fine(make_env) -> None:
    env = make_env(idle_limit=100)
    bridge = env.river.bridges[0]
    ic = InitialCondition.on_river(env.river, bridge.s_m - 10.0, z_m=bridge.z_bottom_m - 2.0)
    env.reset(options={"ic": ic})
    for _ in range(20):
        _, _, terminated, _, info = env.step(FORWARD)
        assert not terminated, info["end_reason"]


def test_out_of_volume_vertical_when_climbing(make_env) -> None:
    env = make_env(idle_limit=100)
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    infos, terminated, _ = _fly(env, UP, 30)
    assert infos[-1]["end_reason"] is EndReason.OUT_OF_VOLUME_VERTICAL and terminated
    top = env.config.altitude_band_m[1]
    assert infos[-1]["pose"][2] > top and infos[-2]["pose"][2] <= top


def test_out_of_volume_horizontal_when_sliding_off_the_river(make_env) -> None:
    env = make_env(idle_limit=100)
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    infos, terminated, _ = _fly(env, SLIDE_LEFT, 80)
    assert infos[-1]["end_reason"] is EndReason.OUT_OF_VOLUME_HORIZONTAL and terminated
    assert infos[-1]["lateral_m"] > env.river.width_at(100.0) / 2 - 1.0


def test_yaw_over_deviation_when_turning_away(make_env) -> None:
    env = make_env()
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    infos, terminated, _ = _fly(env, YAW_LEFT, 20)
    assert infos[-1]["end_reason"] is EndReason.YAW_OVER_DEVIATION and terminated
    assert len(infos) == 7  # 6 x 15 deg = 90 deg is still allowed, the 7th turn is not
    assert abs(infos[-1]["yaw_error_rad"]) > np.radians(90)


def test_idle_after_the_configured_steps_without_a_new_segment(make_env) -> None:
    env = make_env(idle_limit=5)
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    infos, terminated, truncated = _fly(env, HOLD, 10)
    assert len(infos) == 5
    assert infos[-1]["end_reason"] is EndReason.IDLE and terminated and not truncated


def test_max_step_reached_is_a_truncation(make_env) -> None:
    env = make_env(max_steps=3)
    env.reset(options={"ic": InitialCondition.on_river(env.river, 100.0, z_m=8.0)})
    infos, terminated, truncated = _fly(env, FORWARD, 10)
    assert len(infos) == 3
    assert infos[-1]["end_reason"] is EndReason.MAX_STEP_REACHED
    assert truncated and not terminated
    assert all(i["end_reason"] is None for i in infos[:-1])


def test_success_at_the_end_of_the_river(make_env) -> None:
    env = make_env()
    river = env.river
    env.reset(options={"ic": InitialCondition.on_river(river, river.length_m - 8.0, z_m=8.0)})
    infos, terminated, truncated = _fly(env, FORWARD, 20)
    assert infos[-1]["end_reason"] is EndReason.SUCCESS and terminated and not truncated
    assert infos[-1]["segment"] == river.n_segments - 1


def test_stepping_after_the_end_is_refused(make_env) -> None:
    from core.sim import EpisodeStateError

    env = make_env(max_steps=1)
    env.reset(seed=0)
    env.step(HOLD)
    with pytest.raises(EpisodeStateError, match="already ended"):
        env.step(HOLD)
