"""Pilots fly through the loop exactly as the same controller stepping the env itself.

The reference below is the env's own step loop (what the evaluations ran before they
went through ``StepLoop``): same actions, same rewards, same ending, step for step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from core.actions import NOOP, Action
from core.overseer import ScriptedOverseer
from core.runner import Episode, fly_episode, sim_rig
from core.runner.pilots import (
    Pilot,
    branchwise_random_pilot,
    overseer_alone,
    scripted_pilot,
    stand_in_policy,
    uniform_random_pilot,
)
from core.sim import RiverConfig, RiverEnv
from core.sim.scripted_pilot import ScriptedPilot

Choose = Callable[[RiverEnv, np.ndarray], Action]


def _env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=2, max_steps=60))


def _reference(env: RiverEnv, choose: Choose, ic_seed: int) -> list[tuple[Action, float]]:
    """(action, reward) per step of ``choose`` stepping the env itself."""
    obs, _ = env.reset(seed=ic_seed)
    flown = []
    while True:
        action = choose(env, obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        flown.append((action, float(reward)))
        if terminated or truncated:
            return flown


def _through_the_loop(pilot: Pilot | Callable[[RiverEnv], Pilot], ic_seed: int) -> Episode:
    return fly_episode(sim_rig(_env(), pilot, ic_seed=ic_seed), stand_in_policy())


def _flown(episode: Episode) -> list[tuple[Action, float]]:
    return [(s.executed_action, float(s.true_reward or 0.0)) for s in episode.history]


def test_the_overseer_alone_flies_as_its_search_does() -> None:
    # One overseer per flight (its generator is part of what it decides on).
    alone = ScriptedOverseer(seed=3)
    reference = ScriptedOverseer(seed=3)
    expected = _reference(_env(), lambda env, _obs: reference.best_action(env), 4)
    episode = _through_the_loop(overseer_alone(alone), 4)
    assert _flown(episode) == expected
    assert episode.interventions == 0


def test_the_uniform_random_pilot_draws_one_index_per_step() -> None:
    from core.actions import all_actions

    actions, rng = all_actions(), np.random.default_rng(7)
    expected = _reference(_env(), lambda _env, _obs: actions[int(rng.integers(81))], 1)
    episode = _through_the_loop(uniform_random_pilot(np.random.default_rng(7)), 1)
    assert _flown(episode) == expected


def test_the_branchwise_random_pilot_draws_one_choice_per_branch() -> None:
    rng = np.random.default_rng(5)
    expected = _reference(_env(), lambda _env, _obs: tuple(rng.integers(0, 3, size=4)), 0)
    episode = _through_the_loop(branchwise_random_pilot(np.random.default_rng(5)), 0)
    assert _flown(episode) == [(tuple(int(v) for v in a), r) for a, r in expected]


def test_the_scripted_pilot_sees_the_patch_grid_the_env_gives() -> None:
    reference = ScriptedPilot()
    expected = _reference(_env(), lambda _env, obs: reference.act(obs), 6)
    episode = _through_the_loop(scripted_pilot(), 6)
    assert _flown(episode) == expected and len(expected) > 10


def test_the_stand_in_policy_leaves_the_global_random_state_alone() -> None:
    stand_in_policy.cache_clear()
    torch.manual_seed(11)
    before = torch.random.get_rng_state()
    net = stand_in_policy()
    assert torch.equal(torch.random.get_rng_state(), before)
    assert stand_in_policy() is net
    assert net.act(np.zeros(256, dtype=np.uint8), NOOP, None, greedy=True).action is not None
