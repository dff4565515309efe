"""Bad input to the simulator is a ValueError subclass that names the problem."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import InvalidActionError
from core.sim import (
    EpisodeStateError,
    InitialCondition,
    InvalidInitialConditionError,
    InvalidSeedError,
    RiverConfig,
    RiverEnv,
    SimConfigError,
    UnknownPresetError,
)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ((1, 1, 1), "4 branches"),
        ([[1, 1], [1, 1]], "4 branches"),
        ((1, 1, 3, 1), "must be 0, 1 or 2, got 3"),
        ((1, -1, 1, 1), "must be 0, 1 or 2, got -1"),
        ((1, 1.5, 1, 1), "integers"),
        (np.array([0.0, 1.0, 2.5, 1.0]), "integers"),
    ],
)
def test_actions_outside_the_space(make_env, action, message: str) -> None:
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=message):
        env.step(action)
    # The refused action did not move anything.
    assert env.current_info()["step"] == 0


def test_integral_numpy_actions_are_accepted(make_env) -> None:
    env = make_env()
    env.reset(seed=0)
    env.step(np.array([1, 1, 0, 1], dtype=np.int64))
    env.step(np.array([1.0, 1.0, 0.0, 1.0]))
    assert env.current_info()["step"] == 2


def test_unknown_preset_and_negative_seed() -> None:
    with pytest.raises(UnknownPresetError, match="'wild'"):
        RiverConfig(preset="wild")
    with pytest.raises(UnknownPresetError, match="easy, medium, hard"):
        RiverEnv(preset="wild")
    with pytest.raises(InvalidSeedError, match="river_seed must be >= 0"):
        RiverEnv(preset="easy", river_seed=-3)
    with pytest.raises(InvalidSeedError, match="integer"):
        RiverConfig(river_seed="7")  # type: ignore[arg-type]


def test_negative_reset_seed(make_env) -> None:
    with pytest.raises(InvalidSeedError, match="reset seed must be >= 0"):
        make_env().reset(seed=-1)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"max_steps": 0}, "max_steps"),
        ({"idle_limit": -5}, "idle_limit"),
        ({"perception_noise": 1.5}, "perception_noise"),
        ({"fov_deg": 0.0}, "fov_deg"),
        ({"mask_size": 64}, "mask_size"),
        ({"altitude_band_m": (10.0, 5.0)}, "altitude_band_m"),
        ({"spawn_altitude_m": (0.5, 30.0)}, "spawn_altitude_m"),
        ({"segment_length_m": float("nan")}, "segment_length_m"),
    ],
)
def test_bad_config_values(overrides: dict, message: str) -> None:
    with pytest.raises(SimConfigError, match=message):
        RiverConfig(**overrides)


def test_unknown_setting_and_render_mode(medium_river) -> None:
    with pytest.raises(SimConfigError, match=r"unknown RiverEnv setting.*colour"):
        RiverEnv(preset="medium", colour="blue", river=medium_river)
    with pytest.raises(SimConfigError, match="render_mode"):
        RiverEnv(render_mode="human", river=medium_river)


def test_bad_reset_options(make_env) -> None:
    env = make_env()
    with pytest.raises(SimConfigError, match="unknown reset option"):
        env.reset(options={"start": 3})
    with pytest.raises(SimConfigError, match="ic_index"):
        env.reset(options={"ic_index": 0})  # the config holds no ICs
    with pytest.raises(InvalidInitialConditionError, match="InitialCondition"):
        env.reset(options={"ic": (0.0, 0.0, 5.0, 0.0)})


def test_initial_condition_outside_the_corridor(make_env) -> None:
    env = make_env()
    river = env.river
    with pytest.raises(InvalidInitialConditionError, match="OutOfVolumeVertical"):
        env.reset(options={"ic": InitialCondition.on_river(river, 50.0, z_m=50.0)})
    with pytest.raises(InvalidInitialConditionError, match="OutOfVolumeHorizontal"):
        env.reset(options={"ic": InitialCondition.on_river(river, 50.0, lateral_m=40.0)})
    b = river.bridges[0]
    with pytest.raises(InvalidInitialConditionError, match="Collision"):
        env.reset(options={"ic": InitialCondition.on_river(river, b.s_m, z_m=b.z_bottom_m + 0.5)})


def test_calls_before_reset(make_env) -> None:
    env = make_env()
    with pytest.raises(EpisodeStateError, match="reset"):
        env.step((1, 1, 1, 1))
    with pytest.raises(EpisodeStateError, match="reset"):
        env.render_mask()
    with pytest.raises(EpisodeStateError, match="reset"):
        env.snapshot()
