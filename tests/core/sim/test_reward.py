"""Reward: 1 for entering a segment not visited before in the episode, else 0."""

from __future__ import annotations

import numpy as np

from core.actions import ActionSwitches
from core.sim import InitialCondition

FORWARD = (1, 1, 0, 1)
BACK = (1, 1, 2, 1)


def test_reward_counts_newly_visited_segments_and_a_revisit_pays_nothing(make_env) -> None:
    env = make_env(switches=ActionSwitches(block_backward=False), idle_limit=200)
    river = env.river
    env.reset(options={"ic": InitialCondition.on_river(river, 100.5, z_m=8.0)})
    seen = {env.current_info()["segment"]}
    plan = [FORWARD] * 12 + [BACK] * 12 + [FORWARD] * 20
    rewards, revisits = [], 0
    for action in plan:
        _, reward, terminated, _, info = env.step(action)
        new = info["segment"] not in seen
        assert reward == (1.0 if new else 0.0)
        if not new and action == FORWARD and info["segment"] != river.segment_of(100.5):
            revisits += 1
        seen.add(info["segment"])
        rewards.append(reward)
        assert info["segments_covered"] == sum(rewards)
        assert info["coverage"] == sum(rewards) / river.n_segments
        assert not terminated
    assert revisits > 0  # the flight back and forth really re-entered visited segments
    assert sum(rewards) == len(seen) - 1  # the spawn segment is not "entered"
    assert sum(rewards) >= 4  # segments 21..24 (5 m each) after flying from s = 100.5 to 120.5


def test_segment_follows_arc_length(make_env) -> None:
    env = make_env()
    env.reset(options={"ic": InitialCondition.on_river(env.river, 52.0, z_m=8.0)})
    assert env.current_info()["segment"] == 10
    segs = [env.step(FORWARD)[4]["segment"] for _ in range(10)]
    assert segs == sorted(segs) and segs[-1] >= 11
    assert np.all(np.diff(segs) <= 1)
