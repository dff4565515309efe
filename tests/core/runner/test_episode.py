"""Flying an episode (``fly_episode``): the HITL protocol's buffer invariants, exclusions,
determinism, seeded resets, in-flight weight swaps, the end hook and the Episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.buffer import HitlBuffer, HitlStep
from core.model import RiverNet
from core.overseer import OverseerConfig, ScriptedOverseer
from core.runner import (
    Episode,
    Execution,
    LoopObserver,
    LoopStep,
    ScriptedDecider,
    Unreviewed,
    fly_episode,
    sim_rig,
)
from core.runner.pilots import Pilot
from core.sim import InitialCondition, ResetChoiceError, RiverConfig, RiverEnv
from tests.core.runner.policies import forward_net


def hitl(
    env: RiverEnv,
    net: RiverNet,
    overseer: ScriptedOverseer | None,
    *,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
    reset_seed: int | None = None,
    seed: int = 0,
    greedy: bool = False,
    observers: list[LoopObserver] | None = None,
) -> tuple[list[HitlStep], Episode]:
    """One episode of ``net`` under ``overseer`` (None: nobody), as the evaluations fly it."""
    decider = ScriptedDecider(overseer, env) if overseer is not None else Unreviewed()
    rig = sim_rig(env, decider, ic_seed=ic_seed, ic=ic, reset_seed=reset_seed)
    episode = fly_episode(rig, net, observers=observers or (), seed=seed, greedy=greedy)
    return list(episode.history), episode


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
    steps, summary = hitl(env, net, ScriptedOverseer(seed=0), ic_seed=3, seed=0)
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
    steps, summary = hitl(env, net, blind, ic=edge_ic(env), seed=0, greedy=True)
    assert len(steps) == 1 and summary.end_reason == "OutOfVolumeHorizontal"
    assert steps[0].excluded and not steps[0].intervened
    # With no overseer at all the crash is unhandled too.
    steps, _ = hitl(env, net, None, ic=edge_ic(env), seed=0, greedy=True)
    assert steps[-1].excluded and steps[-1].label == 0.0


def test_a_working_overseer_prevents_the_crash(env: RiverEnv) -> None:
    net = forward_net()
    steps, summary = hitl(env, net, ScriptedOverseer(seed=0), ic=edge_ic(env), seed=0, greedy=True)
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
        steps, _ = hitl(env, net, ScriptedOverseer(seed=4), ic_seed=7, seed=11)
        return [(s.agent_action, s.executed_action, s.intervened, s.true_reward) for s in steps]

    assert once() == once()


def test_ic_choice_is_validated(env: RiverEnv) -> None:
    net = RiverNet()
    with pytest.raises(ResetChoiceError, match="exactly one"):
        hitl(env, net, None)
    with pytest.raises(ResetChoiceError, match="exactly one"):
        hitl(env, net, None, ic_seed=1, ic=edge_ic(env))


def test_reset_seed_seeds_a_given_ic_reproducibly() -> None:
    noisy = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=15, perception_noise=0.3))
    ic = edge_ic(noisy)
    torch.manual_seed(2)
    net = RiverNet()

    def obs(reset_seed: int) -> list[np.ndarray]:
        steps, _ = hitl(noisy, net, None, ic=ic, seed=1, reset_seed=reset_seed)
        return [s.obs for s in steps]

    same, again, other = obs(5), obs(5), obs(6)
    assert all(np.array_equal(a, b) for a, b in zip(same, again, strict=True))
    assert len(same) == len(again)
    # The perception-noise stream follows the reset seed.
    assert not all(np.array_equal(a, b) for a, b in zip(same, other, strict=False))
    with pytest.raises(ResetChoiceError, match="reset_seed"):
        hitl(noisy, net, None, ic_seed=1, reset_seed=5)


class _SwapAt(LoopObserver):
    """An observer that loads ``new`` into ``net`` in place after step ``k``."""

    def __init__(self, net: RiverNet, new: RiverNet, k: int) -> None:
        self.net, self.new, self.k, self.n = net, new, k, 0

    def on_step(self, step: LoopStep, execution: Execution) -> None:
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
    steps, summary = hitl(env, flown, None, ic_seed=3, seed=9, observers=[_SwapAt(flown, new, k)])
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


class _Ends(LoopObserver):
    """Remembers every ``on_end`` it hears."""

    def __init__(self) -> None:
        self.reasons: list[str | None] = []

    def on_end(self, reason: str | None) -> None:
        self.reasons.append(reason)


def test_the_loop_tells_the_end_once_and_knows_the_final_observation(env: RiverEnv) -> None:
    ends = _Ends()
    _, episode = hitl(env, forward_net(), None, ic=edge_ic(env), greedy=True, observers=[ends])
    assert ends.reasons == [str(episode.end_reason)] == ["OutOfVolumeHorizontal"]
    assert episode.final_obs is not None and episode.final_obs.shape == (256,)
    # The state the episode ended in, as the simulator itself patchifies it.
    assert np.array_equal(episode.final_obs, env.current_observation())


def test_a_step_budget_stops_the_episode_and_says_so() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=120))
    ends = _Ends()
    rig = sim_rig(env, Unreviewed(), ic_seed=3)
    episode = fly_episode(rig, forward_net(), observers=[ends], max_steps=4, greedy=True)
    assert episode.steps == 4 and episode.end_reason is None and episode.final_obs is None
    assert ends.reasons == ["stopped after 4 steps"]
    assert episode.to_dict()["end_reason"] is None


def test_the_episode_record_and_its_totals() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=30))
    _, episode = hitl(env, forward_net(), ScriptedOverseer(seed=0), ic_seed=3)
    assert episode.river_seed == 0 and episode.ic_seed == 3 and episode.steps == 30
    light = episode.without_record()
    assert light.history == () and light.final_obs is None
    assert light.to_dict() == episode.to_dict()
    assert list(episode.to_dict()) == [
        "river_seed",
        "ic_seed",
        "steps",
        "total_reward",
        "segments_covered",
        "n_segments",
        "coverage",
        "interventions",
        "intervention_rate",
        "end_reason",
    ]
    assert episode.intervention_rate == episode.interventions / 30


def test_a_pilot_flies_every_step_and_none_is_an_intervention() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=20))
    hover = (1, 1, 1, 1)
    rig = sim_rig(env, Pilot("hover", lambda _request: hover), ic_seed=2)
    episode = fly_episode(rig, forward_net(), greedy=True)
    assert all(s.executed_action == hover for s in episode.history)
    assert all(s.agent_action != hover for s in episode.history)  # proposed, never flown
    assert episode.interventions == 0 and episode.intervention_rate == 0.0
