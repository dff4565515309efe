"""``reset_env``: a seeded random start or a given one, never both, never neither."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim import InitialCondition, ResetChoiceError, RiverConfig, RiverEnv, reset_env


def _env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="easy", river_seed=1))


def test_an_ic_seed_resets_as_the_env_does() -> None:
    obs, info = reset_env(_env(), 5)
    again, info_again = _env().reset(seed=5)
    assert np.array_equal(obs, again) and info["ic"] == info_again["ic"]


def test_a_given_ic_starts_there() -> None:
    env = _env()
    ic = InitialCondition.on_river(env.river, 40.0)
    _, info = reset_env(env, ic=ic, reset_seed=3)
    assert info["ic"] == ic


@pytest.mark.parametrize(
    ("ic_seed", "with_ic", "reset_seed", "match"),
    [
        (None, False, None, "exactly one"),
        (1, True, None, "exactly one"),
        (1, False, 2, "reset_seed"),
    ],
)
def test_a_wrong_choice_is_refused(
    ic_seed: int | None, with_ic: bool, reset_seed: int | None, match: str
) -> None:
    env = _env()
    ic = InitialCondition.on_river(env.river, 40.0) if with_ic else None
    with pytest.raises(ResetChoiceError, match=match):
        reset_env(env, ic_seed, ic, reset_seed=reset_seed)
