"""The scripted pilot follows the river from the patch grid and beats a random policy."""

from __future__ import annotations

import numpy as np

from core.runner import fly_episode, sim_rig
from core.runner.pilots import branchwise_random_pilot, scripted_pilot, stand_in_policy
from core.sim.scripted_pilot import FORWARD, YAW_LEFT, YAW_RIGHT, ScriptedPilot, trace_river


def _grid(rows: dict[int, range]) -> np.ndarray:
    g = np.zeros((16, 16), dtype=bool)
    for r, cols in rows.items():
        g[r, list(cols)] = True
    return g


def test_trace_follows_the_river_not_a_separate_blob() -> None:
    rows = {r: range(5, 11) for r in range(8, 16)}
    rows[7] = range(5, 11)
    g = _grid(rows)
    g[6, 13:16] = True  # a tributary / reflection off to the side, not connected
    trace = trace_river(g)
    assert [r for r, _ in trace] == list(range(15, 6, -1))
    assert all(c == 7.5 for _, c in trace)


def test_turns_towards_a_river_bending_right_and_goes_straight_when_centred() -> None:
    pilot = ScriptedPilot()
    bend = _grid({r: range(max(0, 4 + (15 - r)), min(16, 11 + (15 - r))) for r in range(6, 16)})
    assert pilot.act(bend.reshape(-1)) == YAW_RIGHT
    pilot.reset()
    straight = _grid({r: range(4, 12) for r in range(6, 16)})
    assert pilot.act(straight.reshape(-1)) == FORWARD


def test_scripted_beats_random_on_the_medium_river(make_env) -> None:
    env = make_env()
    net = stand_in_policy()
    scripted = fly_episode(sim_rig(env, scripted_pilot(), ic_seed=0), net)
    rand = fly_episode(
        sim_rig(env, branchwise_random_pilot(np.random.default_rng(0)), ic_seed=0), net
    )
    assert scripted.total_reward >= 30
    assert scripted.total_reward > rand.total_reward
    assert scripted.segments_covered == scripted.total_reward


def test_caps_turns_in_a_row_and_flies_on_when_blind() -> None:
    pilot = ScriptedPilot()
    bend = _grid({r: range(max(0, 4 + (15 - r)), min(16, 11 + (15 - r))) for r in range(6, 16)})
    actions = [pilot.act(bend.reshape(-1)) for _ in range(4)]
    assert actions == [YAW_RIGHT] * 3 + [FORWARD]  # no spin into a yaw violation
    pilot.reset()
    blind = [pilot.act(np.zeros(256, dtype=np.int8)) for _ in range(pilot.max_blind_forward + 1)]
    assert blind[:-1] == [FORWARD] * pilot.max_blind_forward
    assert blind[-1] in (YAW_LEFT, YAW_RIGHT)


def test_trace_steps_over_a_deck_band() -> None:
    rows = {r: range(5, 11) for r in range(6, 16) if r not in (9, 10)}
    trace = trace_river(_grid(rows))
    assert [r for r, _ in trace] == [15, 14, 13, 12, 11, 8, 7, 6]
