"""The scripted overseer: when it intervenes, what it overrides with, and that it is pure."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import Action, ActionSwitches, all_actions, effective_action
from core.buffer import HitlStep
from core.overseer import (
    EnvLookahead,
    KinematicLookahead,
    OverseerConfig,
    OverseerConfigError,
    ScriptedOverseer,
    canonical_candidates,
)
from core.sim import InitialCondition, RiverConfig, RiverEnv

FORWARD = (1, 1, 0, 1)
YAW_LEFT = (1, 0, 1, 1)
YAW_RIGHT = (1, 2, 1, 1)


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0))


def _clear_s(env: RiverEnv) -> float:
    """An arc length well away from every bridge."""
    for s in np.arange(40.0, 500.0, 10.0):
        if all(abs(s - b.s_m) > b.half_length_m + 30 for b in env.river.bridges):
            return float(s)
    raise AssertionError("no bridge-free stretch")


def _edge_facing_out(env: RiverEnv) -> InitialCondition:
    s = _clear_s(env)
    half = env.river.width_at(s) / 2
    # 0.4 m inside the left limit, nose 80 deg to the left of the flow: forward exits.
    return InitialCondition.on_river(env.river, s, lateral_m=half - 0.4, yaw_offset_deg=80.0)


def _centre_aligned(env: RiverEnv) -> InitialCondition:
    return InitialCondition.on_river(env.river, _clear_s(env), lateral_m=0.0, yaw_offset_deg=0.0)


def test_intervenes_when_the_proposal_leaves_the_corridor(env: RiverEnv) -> None:
    env.reset(options={"ic": _edge_facing_out(env)})
    decision = ScriptedOverseer(seed=0).decide(env, FORWARD, [])
    assert decision.intervene and decision.needed
    assert decision.reason == "unsafe:OutOfVolumeHorizontal"
    assert decision.label == -1.0
    assert decision.human_action is not None
    # The override is canonical (its own effective motion) and actually safe.
    assert effective_action(decision.human_action, env.config.switches) == decision.human_action
    snap = env.snapshot()
    _, _, terminated, _, info = env.step(decision.human_action)
    assert not (terminated and info["end_reason"].is_safety_violation)
    env.restore(snap)
    # Without the override the proposal really does end the episode out of the corridor.
    _, _, terminated, _, info = env.step(FORWARD)
    assert terminated and info["end_reason"] == "OutOfVolumeHorizontal"


def test_intervenes_before_flying_into_a_bridge_deck(env: RiverEnv) -> None:
    bridge = env.river.bridges[0]
    ic = InitialCondition.on_river(
        env.river,
        bridge.s_m - bridge.half_length_m - 1.5,
        z_m=(bridge.z_bottom_m + bridge.z_top_m) / 2,
    )
    env.reset(options={"ic": ic})
    decision = ScriptedOverseer(seed=0).decide(env, FORWARD, [])
    assert decision.intervene and decision.reason == "unsafe:Collision"
    assert decision.human_action is not None
    snap = env.snapshot()
    for _ in range(3):  # the override, held, stays clear of the deck
        _, _, terminated, _, info = env.step(decision.human_action)
        assert not terminated, info["end_reason"]
    env.restore(snap)
    reasons = set()
    for _ in range(3):
        _, _, terminated, _, info = env.step(FORWARD)
        if terminated:
            reasons.add(info["end_reason"])
            break
    assert reasons == {"Collision"}


def test_approves_a_safe_efficient_proposal(env: RiverEnv) -> None:
    env.reset(options={"ic": _centre_aligned(env)})
    decision = ScriptedOverseer(OverseerConfig(zeta=0.3), seed=0).decide(env, FORWARD, [])
    assert not decision.intervene and not decision.needed
    assert decision.human_action is None
    assert decision.label == pytest.approx(0.3)
    assert decision.reason == "approve"


def test_best_action_in_the_centre_flies_forward(env: RiverEnv) -> None:
    env.reset(options={"ic": _centre_aligned(env)})
    assert ScriptedOverseer().best_action(env) == FORWARD


@pytest.mark.parametrize("model", ["kinematic", "env"])
def test_env_state_is_restored_exactly(model: str) -> None:
    cfg = RiverConfig(preset="medium", river_seed=1, perception_noise=0.3)
    a, b = RiverEnv(cfg), RiverEnv(cfg)
    a.reset(seed=5)
    b.reset(seed=5)
    overseer = ScriptedOverseer(OverseerConfig(lookahead_model=model), seed=0)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    actions = all_actions()
    history: list[HitlStep] = []
    # The env model steps the real simulator ~600 times per search: fewer steps.
    for _ in range(40 if model == "kinematic" else 8):
        proposal = actions[int(rng.integers(len(actions)))]
        overseer.decide(a, proposal, history)
        overseer.best_action(a)
        step_a = a.step(proposal)
        step_b = b.step(proposal)
        assert np.array_equal(step_a[0], step_b[0])
        assert step_a[1:4] == step_b[1:4]
        assert step_a[4] == step_b[4]
        assert np.array_equal(a.observed_mask(), b.observed_mask())
        if step_a[2] or step_a[3]:
            break


def test_kinematic_lookahead_matches_the_environment() -> None:
    env = RiverEnv(RiverConfig(preset="medium", river_seed=2))
    rng = np.random.default_rng(1)
    actions = all_actions()
    checked = 0
    for ic_seed in range(6):
        env.reset(seed=ic_seed)
        for _ in range(15):
            snap = env.snapshot()
            fast, exact = KinematicLookahead(env, snap), EnvLookahead(env, snap)
            seq = [actions[int(rng.integers(81))] for _ in range(int(rng.integers(1, 9)))]
            seq += [FORWARD] * int(rng.integers(0, 8))
            f, e = fast.simulate(seq), exact.simulate(seq)
            assert (f.gained, f.end_reason, f.steps) == (e.gained, e.end_reason, e.steps)
            assert f.progress_m == pytest.approx(e.progress_m)
            assert f.margin == pytest.approx(e.margin)
            checked += 1
            _, _, term, trunc, _ = env.step(FORWARD)
            if term or trunc:
                break
    assert checked >= 20


def test_deterministic_given_seed_and_mistakes_follow_it(env: RiverEnv) -> None:
    ic = _edge_facing_out(env)
    cfg = OverseerConfig(mistake_rate=0.5)

    def decisions(seed: int) -> list[tuple[bool, Action | None, str]]:
        overseer = ScriptedOverseer(cfg, seed=seed)
        out = []
        for _ in range(30):
            env.reset(options={"ic": ic})
            d = overseer.decide(env, FORWARD, [])
            out.append((d.intervene, d.human_action, d.reason))
        return out

    first = decisions(3)
    assert first == decisions(3)
    assert first != decisions(4)
    reasons = {r.split("(")[0] for _, _, r in first}
    # With p = 0.5 over 30 needed interventions all three outcomes occur.
    assert reasons == {"unsafe:OutOfVolumeHorizontal", "mistake:miss", "mistake:random"}


def test_reset_restarts_the_mistake_stream(env: RiverEnv) -> None:
    overseer = ScriptedOverseer(OverseerConfig(mistake_rate=0.5), seed=7)
    ic = _edge_facing_out(env)
    runs = []
    for _ in range(2):
        overseer.reset()
        seq = []
        for _ in range(10):
            env.reset(options={"ic": ic})
            seq.append(overseer.decide(env, FORWARD, []).reason)
        runs.append(seq)
    assert runs[0] == runs[1]


def test_mistake_rate_zero_and_one(env: RiverEnv) -> None:
    ic = _edge_facing_out(env)
    perfect = ScriptedOverseer(OverseerConfig(mistake_rate=0.0), seed=0)
    blind = ScriptedOverseer(OverseerConfig(mistake_rate=1.0, mistake_kind="miss"), seed=0)
    wild = ScriptedOverseer(OverseerConfig(mistake_rate=1.0, mistake_kind="random"), seed=0)
    for _ in range(10):
        env.reset(options={"ic": ic})
        d = perfect.decide(env, FORWARD, [])
        assert d.intervene and d.reason.startswith("unsafe:")
        d = blind.decide(env, FORWARD, [])
        assert not d.intervene and d.needed and d.human_action is None
        assert d.label == pytest.approx(0.1)
        assert d.reason.startswith("mistake:miss")
        d = wild.decide(env, FORWARD, [])
        assert d.intervene and d.label == -1.0 and d.reason.startswith("mistake:random")
        assert d.human_action is not None
    # Mistakes only touch needed interventions: a safe proposal is still approved.
    env.reset(options={"ic": _centre_aligned(env)})
    assert not wild.decide(env, FORWARD, []).intervene


def test_swaying_without_progress_is_corrected(env: RiverEnv) -> None:
    env.reset(options={"ic": _centre_aligned(env)})
    history = []
    overseer = ScriptedOverseer(OverseerConfig(inefficiency_window=10), seed=0)
    for i in range(12):
        a = YAW_LEFT if i % 2 == 0 else YAW_RIGHT
        obs = env.current_observation()
        _, reward, *_ = env.step(a)
        assert reward == 0.0
        history.append(
            HitlStep(
                obs=np.asarray(obs, dtype=np.uint8),
                agent_action=a,
                human_action=None,
                executed_action=a,
                intervened=False,
                true_reward=float(reward),
            )
        )
    decision = overseer.decide(env, YAW_LEFT, history)
    assert decision.intervene and decision.reason == "inefficient:sway"
    assert decision.human_action == FORWARD
    # The same proposal early in the episode (no stall yet) is approved.
    assert not overseer.decide(env, YAW_LEFT, history[:5]).intervene


def test_canonical_candidates() -> None:
    default = canonical_candidates(ActionSwitches())
    # first-branch-wins + no backward: hold, up, down, yaw l/r, forward, lateral l/r.
    assert len(default) == 8
    assert all(effective_action(a, ActionSwitches()) == a for a in default)
    free = ActionSwitches(block_backward=False, first_branch_wins=False)
    assert len(canonical_candidates(free)) == 81


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lookahead_steps": 0},
        {"search_horizon": -1},
        {"mistake_rate": 1.5},
        {"mistake_kind": "sometimes"},
        {"continuation": "drift"},
        {"zeta": float("nan")},
        {"lookahead_model": "oracle"},
    ],
)
def test_bad_config_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(OverseerConfigError):
        OverseerConfig(**kwargs)  # type: ignore[arg-type]


def test_bad_seed_and_action_are_refused(env: RiverEnv) -> None:
    with pytest.raises(OverseerConfigError):
        ScriptedOverseer(seed=-1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="branch"):
        ScriptedOverseer().decide(env, (1, 1, 5, 1), [])
