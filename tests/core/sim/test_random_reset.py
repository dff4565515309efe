"""A random reset always starts a flyable episode, and the seeds that worked before
the redraw still start where they did (the committed paper results depend on them)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.sim import InitialCondition
from core.sim.corridor import corridor_violation
from core.sim.errors import InvalidInitialConditionError
from core.sim.initial_conditions import SPAWN_DRAWS, sample_initial_condition
from tests.core.sim.random_ic_cases import draw, env_of, load_fixture

# (preset, river, reset seed) whose first draw fell outside the corridor (the old code
# raised on them): river 271 is `spar bench paper --first-seed 171`'s second IC.
FIRST_DRAW_OUTSIDE = [
    ("medium", 271, 1910833487),
    ("medium", 259, 25),
    ("medium", 266, 25),
    ("medium", 300, 25),
]


@pytest.mark.parametrize("case", FIRST_DRAW_OUTSIDE, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_a_draw_outside_the_corridor_is_redrawn_from_the_seeds_stream(
    case: tuple[str, int, int],
) -> None:
    preset, river_seed, reset_seed = case
    env = env_of(preset, river_seed)
    _, info = env.reset(seed=reset_seed)
    ic = info["ic"]
    assert corridor_violation(env.river, ic.pose, env._limits)[0] is None
    assert info["end_reason"] is None and info["step"] == 0
    again = env.reset(seed=reset_seed)[1]["ic"]
    assert again == ic  # the redraw is deterministic: same seed, same start


def test_hundreds_of_random_resets_across_the_presets_all_start() -> None:
    started = 0
    for preset in ("easy", "medium", "hard"):
        rivers = [0, 1, 2, 3] + ([271, 259] if preset == "medium" else [])
        for river_seed in rivers:
            env = env_of(preset, river_seed)
            for reset_seed in range(60):
                _, info = env.reset(seed=reset_seed)
                assert info["end_reason"] is None
                started += 1
    assert started == 3 * 4 * 60 + 2 * 60


def test_seeds_that_started_before_still_draw_the_same_ic() -> None:
    rows = load_fixture()
    assert len(rows) == 270
    for preset, river_seed, reset_seed, *before in rows:
        now = draw((preset, river_seed, reset_seed))[3:]
        case = f"{preset} river {river_seed} seed {reset_seed}"
        same = [
            math.isclose(a, b, rel_tol=0, abs_tol=1e-9) for a, b in zip(now, before, strict=True)
        ]
        assert all(same), f"{case}: {now} != {before}"


def test_an_explicit_ic_outside_the_corridor_still_raises_saying_why() -> None:
    env = env_of("medium", 271)
    bad = InitialCondition.on_river(env.river, 50.0, lateral_m=60.0)
    with pytest.raises(InvalidInitialConditionError, match="OutOfVolumeHorizontal"):
        env.reset(seed=0, options={"ic": bad})


def test_a_river_with_no_valid_start_says_so() -> None:
    env = env_of("medium", 271)
    tried: list[InitialCondition] = []

    def refuse(ic: InitialCondition) -> bool:
        tried.append(ic)
        return False

    with pytest.raises(InvalidInitialConditionError, match=f"medium river 271 in {SPAWN_DRAWS}"):
        sample_initial_condition(
            env.river,
            np.random.default_rng(0),
            altitude_m=(4.0, 12.0),
            max_yaw_offset_deg=30.0,
            valid=refuse,
        )
    assert 0 < len(tried) <= SPAWN_DRAWS
