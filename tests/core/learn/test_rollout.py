"""HITL rollouts and evaluations: buffer invariants, exclusions, determinism, baselines."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.actions import NOOP_INDEX
from core.buffer import HitlBuffer
from core.learn.rollout import (
    EvalResult,
    RolloutError,
    evaluate_overseer_alone,
    evaluate_policy,
    evaluate_random,
    make_env_factory,
    run_hitl_episode,
)
from core.learn.seeds import EpisodeSpec
from core.model import RiverNet
from core.overseer import OverseerConfig, ScriptedOverseer
from core.sim import InitialCondition, RiverConfig, RiverEnv


def forward_net() -> RiverNet:
    """A RiverNet whose policy all but always proposes 'forward' (a reckless pilot)."""
    torch.manual_seed(0)
    net = RiverNet()
    last = net.policy_head[2]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        bias = torch.full((4, 3), -8.0)
        bias[:, NOOP_INDEX] = 8.0
        bias[2] = torch.tensor([8.0, -8.0, -8.0])  # longitudinal: forward
        last.bias.copy_(bias.flatten())
    return net


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=120))


def edge_ic(env: RiverEnv) -> InitialCondition:
    s = 60.0
    assert all(abs(s - b.s_m) > b.half_length_m + 20 for b in env.river.bridges)
    half = env.river.width_at(s) / 2
    return InitialCondition.on_river(env.river, s, lateral_m=half - 0.4, yaw_offset_deg=80.0)


def test_hitl_steps_satisfy_the_buffer_contract(env: RiverEnv) -> None:
    torch.manual_seed(1)
    net = RiverNet()
    steps, summary = run_hitl_episode(env, net, ScriptedOverseer(seed=0), ic_seed=3, seed=0)
    HitlBuffer().append_episode(steps)  # accepted by the shared contract
    assert summary.steps == len(steps)
    assert [s.done for s in steps] == [False] * (len(steps) - 1) + [True]
    assert all(s.end_reason is None for s in steps[:-1])
    assert steps[-1].end_reason == summary.end_reason
    assert summary.interventions == sum(s.intervened for s in steps)
    assert summary.total_reward == sum(s.true_reward or 0.0 for s in steps)
    for s in steps:
        assert s.obs.dtype == np.uint8 and s.obs.shape == (256,)
        if s.intervened:
            assert s.human_action is not None and s.executed_action == s.human_action
            assert s.label == -1.0
        else:
            assert s.human_action is None and s.executed_action == s.agent_action
            assert s.label == pytest.approx(0.1)
        assert np.isfinite(s.agent_logp) and s.agent_logp <= 0.0
    assert not any(s.excluded for s in steps[:-1])


def test_unhandled_violation_terminal_is_excluded(env: RiverEnv) -> None:
    net = forward_net()
    blind = ScriptedOverseer(OverseerConfig(mistake_rate=1.0, mistake_kind="miss"), seed=0)
    steps, summary = run_hitl_episode(env, net, blind, ic=edge_ic(env), seed=0, greedy=True)
    assert len(steps) == 1 and summary.end_reason == "OutOfVolumeHorizontal"
    assert steps[0].excluded and not steps[0].intervened
    # With no overseer at all the crash is unhandled too.
    steps, _ = run_hitl_episode(env, net, None, ic=edge_ic(env), seed=0, greedy=True)
    assert steps[-1].excluded and steps[-1].label == 0.0


def test_a_working_overseer_prevents_the_crash(env: RiverEnv) -> None:
    net = forward_net()
    steps, summary = run_hitl_episode(
        env, net, ScriptedOverseer(seed=0), ic=edge_ic(env), seed=0, greedy=True
    )
    assert steps[0].intervened and steps[0].agent_action == (1, 1, 0, 1)
    assert steps[0].is_preference
    assert len(steps) > 1
    last = steps[-1]
    assert last.end_reason is not None
    assert not (last.end_reason.is_safety_violation and not last.intervened)
    assert not last.excluded
    assert summary.interventions >= 1


def test_rollout_is_deterministic_given_seeds(env: RiverEnv) -> None:
    torch.manual_seed(2)
    net = RiverNet()

    def once() -> list[tuple[object, ...]]:
        steps, _ = run_hitl_episode(env, net, ScriptedOverseer(seed=4), ic_seed=7, seed=11)
        return [(s.agent_action, s.executed_action, s.intervened, s.true_reward) for s in steps]

    assert once() == once()


def test_ic_choice_is_validated(env: RiverEnv) -> None:
    net = RiverNet()
    with pytest.raises(RolloutError, match="exactly one"):
        run_hitl_episode(env, net, None)
    with pytest.raises(RolloutError, match="exactly one"):
        run_hitl_episode(env, net, None, ic_seed=1, ic=edge_ic(env))


def test_reset_seed_seeds_a_given_ic_reproducibly() -> None:
    noisy = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=15, perception_noise=0.3))
    ic = edge_ic(noisy)
    torch.manual_seed(2)
    net = RiverNet()

    def obs(reset_seed: int) -> list[np.ndarray]:
        steps, _ = run_hitl_episode(noisy, net, None, ic=ic, seed=1, reset_seed=reset_seed)
        return [s.obs for s in steps]

    same, again, other = obs(5), obs(5), obs(6)
    assert all(np.array_equal(a, b) for a, b in zip(same, again, strict=True))
    assert len(same) == len(again)
    # The perception-noise stream follows the reset seed.
    assert not all(np.array_equal(a, b) for a, b in zip(same, other, strict=False))
    with pytest.raises(RolloutError, match="reset_seed"):
        run_hitl_episode(noisy, net, None, ic_seed=1, reset_seed=5)


class _SwapAt:
    """An observer that loads ``new`` into ``net`` in place after step ``k``."""

    def __init__(self, net: RiverNet, new: RiverNet, k: int) -> None:
        self.net, self.new, self.k, self.n = net, new, k, 0

    def on_reset(self, obs: np.ndarray, info: dict[str, object]) -> None:
        pass

    def on_step(self, step: object, decision: object, info: dict[str, object]) -> None:
        self.n += 1
        if self.n == self.k:
            self.net.load_state_dict(self.new.state_dict())


def test_weights_loaded_in_place_by_the_observer_propose_from_the_next_step(
    env: RiverEnv,
) -> None:
    torch.manual_seed(2)
    old = RiverNet()
    new = RiverNet()
    new.encoder.load_state_dict(old.encoder.state_dict())  # a retrain keeps the GRU
    k = 5
    flown = RiverNet()
    flown.load_state_dict(old.state_dict())
    steps, summary = run_hitl_episode(
        env, flown, None, ic_seed=3, seed=9, observer=_SwapAt(flown, new, k)
    )
    assert summary.steps == len(steps) > k
    # Replay the flown sequence through each net from h = 0: steps before the swap were
    # proposed by the old weights, the rest by the new ones with the GRU state carried.
    obs = torch.tensor(np.stack([s.obs for s in steps]), dtype=torch.float32)[None]
    prev = torch.tensor([(1, 1, 1, 1)] + [s.executed_action for s in steps[:-1]])[None]
    agent = torch.tensor([s.agent_action for s in steps])[None]
    logged = torch.tensor([s.agent_logp for s in steps])
    with torch.no_grad():
        replay = {}
        for name, net in (("old", old), ("new", new)):
            z, _ = net.encode(obs, prev)
            replay[name] = RiverNet.log_prob(net.policy_logits(z), agent)[0]
    assert torch.allclose(logged[:k], replay["old"][:k], atol=1e-4)
    assert torch.allclose(logged[k:], replay["new"][k:], atol=1e-4)
    assert not torch.allclose(logged[k:], replay["old"][k:], atol=1e-4)


def test_evaluations_and_baselines() -> None:
    factory = make_env_factory("medium", max_steps=80)
    specs = [EpisodeSpec(0, 0), EpisodeSpec(1, 1)]
    rand = evaluate_random(factory, specs, seed=0)
    alone = evaluate_overseer_alone(factory, specs)
    net = forward_net()
    pol = evaluate_policy(factory, net, specs, greedy=True, name="forward")
    for r in (rand, alone, pol):
        assert isinstance(r, EvalResult) and len(r.episodes) == 2
        d = r.to_dict()
        assert d["n_episodes"] == 2 and sum(d["end_reasons"].values()) == 2
    assert [e.river_seed for e in alone.episodes] == [0, 1]
    # The overseer flies the full 80 steps and covers far more than random proposals.
    assert all(e.steps == 80 for e in alone.episodes)
    assert alone.mean_coverage > rand.mean_coverage + 0.05
    assert evaluate_random(factory, specs, seed=0).to_dict() == rand.to_dict()
    with pytest.raises(RolloutError):
        evaluate_random(factory, [], seed=0)
