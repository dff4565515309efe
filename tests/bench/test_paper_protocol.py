"""bench.paper.protocol and bench.paper.online on a small random-weight checkpoint."""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

import bench.paper.online
import bench.paper.protocol
from bench.paper.method_runs import reward_series, run_ceilings, run_method
from bench.paper.online import SortieWatcher, fly_sorties, run_online, sortie_starts
from bench.paper.protocol import (
    ProtocolSettings,
    collect_hitl,
    make_env,
    quick_settings,
    truncate_after_interventions,
)
from bench.paper.seeding import protocol_river_seed, stream_seed
from bench.paper.solo_flights import evaluate_novice
from core.buffer import HitlBuffer
from core.end_reasons import EndReason
from core.learn import RetrainConfig, product_default_config
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, CheckpointMeta, load_checkpoint, save_checkpoint
from core.overseer import OverseerConfig, ScriptedOverseer
from core.runner import Execution, LoopStep, ScriptedDecider, fly_episode, sim_rig

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("ckpt") / "net.pt"
    save_checkpoint(path, RiverNet(), CheckpointMeta(created_at="fixed"))
    return path


@pytest.fixture(scope="module")
def settings():
    return replace(quick_settings(), max_steps=30)


@pytest.fixture(scope="module")
def hitl(checkpoint, settings):
    return collect_hitl(0, checkpoint, settings)


def test_hitl_data_is_five_episodes_with_a_consistent_table(hitl):
    assert len(hitl.buffer.episodes) == 5
    assert [row["steps"] for row in hitl.table] == [len(e) for e in hitl.buffer.episodes]
    for row, ep in zip(hitl.table, hitl.buffer.episodes, strict=True):
        assert row["interventions"] == sum(s.intervened for s in ep)
        assert row["terminal_excluded"] == ep[-1].excluded
        assert ep[-1].done and not any(s.done for s in ep[:-1])
    assert hitl.buffer.n_interventions > 0  # the overseer does step in on a random policy


def test_hitl_data_is_reproducible_and_seeds_differ(checkpoint, settings, hitl):
    again = collect_hitl(0, checkpoint, settings)
    assert again.table == hitl.table
    for a, b in zip(again.buffer.steps(), hitl.buffer.steps(), strict=True):
        assert a.agent_action == b.agent_action and np.array_equal(a.obs, b.obs)
    other = collect_hitl(1, checkpoint, settings)
    assert other.river_seed != hitl.river_seed
    assert other.ic_seeds != hitl.ic_seeds


def test_sequential_checkpoints_train_on_the_cumulative_buffer(hitl, checkpoint, settings):
    res = run_method(hitl, "SPAR-H", checkpoint, settings, RetrainConfig())
    prefix_steps = np.cumsum([len(e) for e in hitl.buffer.episodes]).tolist()
    assert [r["n_steps"] for r in res["retrain"]] == prefix_steps
    assert len(res["per_checkpoint"]) == 5 and len(res["final"]) == 5
    # Cp4 on IC 4 is the same episode in both evaluations.
    assert res["final"][4] == res["per_checkpoint"][4]
    est = res["reward_estimates"]
    assert len(est["episode0_agent"]["novice"]) == len(hitl.buffer.episodes[0])
    assert len(est["episode4_executed"]["spar_h_cp4"]) == len(hitl.buffer.episodes[4])
    # Retraining moved the reward head (BT on preferences), so the curves differ.
    assert est["episode4_executed"]["novice"] != est["episode4_executed"]["spar_h_cp4"]


def test_evaluations_use_common_random_numbers(hitl, checkpoint, settings):
    novice = evaluate_novice(hitl, checkpoint, settings)
    assert novice == evaluate_novice(hitl, checkpoint, settings)
    # Without interventions IWR has nothing to learn and keeps the novice's weights, so
    # with the same random numbers per IC it must fly exactly the novice's episodes.
    approved = HitlBuffer(
        [
            [
                replace(s, human_action=None, executed_action=s.agent_action, intervened=False)
                for s in ep
            ]
            for ep in hitl.buffer.episodes
        ]
    )
    res = run_method(replace(hitl, buffer=approved), "IWR", checkpoint, settings, RetrainConfig())
    assert all(r["noop_reason"] for r in res["retrain"])
    assert res["final"] == novice["ics"]
    assert res["heldout"] == novice["heldout"]
    assert res["per_checkpoint"] == novice["ics"]


def test_reward_series_agent_and_executed_differ_only_at_overrides(hitl, checkpoint):
    net = load_checkpoint(checkpoint).net
    for ep in hitl.buffer.episodes:
        agent = np.array(reward_series(net, ep, "agent"))
        executed = np.array(reward_series(net, ep, "executed"))
        differs = np.array([s.executed_action != s.agent_action for s in ep])
        assert np.allclose(agent[~differs], executed[~differs])
        if differs.any():
            assert not np.allclose(agent[differs], executed[differs])
    with pytest.raises(ValueError):
        reward_series(net, hitl.buffer.episodes[0], "human")


def _perturbed(ckpt: Checkpoint) -> Checkpoint:
    """A 'retrained' checkpoint: the policy head moved, the GRU encoder untouched."""
    net = copy.deepcopy(ckpt.net)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in net.policy_head.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=gen))
    return Checkpoint(net, replace(ckpt.meta, method="SPAR-H"))


def test_a_retrain_inside_a_sortie_flies_from_the_next_step_and_loses_no_step(checkpoint, settings):
    ckpt = load_checkpoint(checkpoint)
    env = make_env(protocol_river_seed(7), settings)
    _, info = env.reset(seed=12345)
    ic, every = info["ic"], 10

    class Recording(SortieWatcher):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self.t: list[int] = []

        def on_step(self, step: LoopStep, execution: Execution) -> None:
            self.t.append(execution.info["step"])
            super().on_step(step, execution)

    def fly(on_window):
        """One sortie as ``fly_sorties`` flies it, watched by a ``Recording``."""
        flown = Checkpoint(copy.deepcopy(ckpt.net), ckpt.meta)
        watcher = Recording(flown, every, on_window)
        overseer = ScriptedOverseer(seed=5)
        rig = sim_rig(env, ScriptedDecider(overseer, env), ic=ic, reset_seed=12345)
        episode = fly_episode(rig, flown.net, observers=[watcher], seed=stream_seed(0, "x"))
        return flown, list(episode.history), watcher

    _, plain, _ = fly(None)
    new = _perturbed(ckpt)
    windows: list[list] = []

    def swap_once(window, current):
        windows.append(list(window))
        return new if len(windows) == 1 else None

    flown, steps, watcher = fly(swap_once)
    n = len(steps)
    assert n > every and watcher.retrains == 1
    # Until the swap both sorties are the same; from the next step the new weights
    # propose on the same state, GRU hidden state and uniforms, so the log-prob differs.
    for a, b in zip(plain[: every + 1], steps[: every + 1], strict=True):
        assert np.array_equal(a.obs, b.obs)
    assert [s.agent_logp for s in steps[:every]] == [s.agent_logp for s in plain[:every]]
    assert steps[every].agent_logp != plain[every].agent_logp
    # The weights went in place into the flown net, which the watcher hands back.
    last = watcher.checkpoint
    assert last.net is flown.net and last.meta.method == "SPAR-H"
    for k, v in new.net.state_dict().items():
        assert torch.equal(flown.net.state_dict()[k], v)
    # No step lost or doubled across the swap: the env's t is contiguous, the windows
    # tile the sortie, one track point per step.
    assert watcher.t == list(range(1, n + 1))
    assert [s for w in windows for s in w] == steps
    assert [len(w) for w in windows[:-1]] == [every] * (len(windows) - 1)
    assert windows[-1][-1].done and len(watcher.xy) == n


def test_the_learning_arm_leaves_the_novice_untouched(checkpoint, settings):
    novice = load_checkpoint(checkpoint)
    before = {k: v.clone() for k, v in novice.net.state_dict().items()}
    env = make_env(600, settings)
    starts = sortie_starts(env.river, 1)
    rec = fly_sorties(
        0, env, novice, starts, method="SPAR-H", settings=settings, retrain_config=RetrainConfig()
    )
    assert rec["retrains"] > 0
    assert all(torch.equal(v, novice.net.state_dict()[k]) for k, v in before.items())


def test_sortie_starts_are_ordered_along_the_river_and_clear_of_bridges(settings):
    env = make_env(600, settings)
    starts = sortie_starts(env.river, 5)
    s = [env.river.locate(ic.x, ic.y).s_m for ic in starts]
    assert s == sorted(s) and s[-1] < env.river.length_m
    for ic, s_m in zip(starts, s, strict=True):
        assert all(abs(s_m - b.s_m) > b.half_length_m for b in env.river.bridges)
        env.reset(options={"ic": ic})  # a valid start


def test_online_retrains_only_on_windows_with_interventions(checkpoint, settings, monkeypatch):
    configs: list[tuple[str, RetrainConfig]] = []
    real = bench.paper.online.retrain

    def spy(ckpt, buf, method, config):
        configs.append((str(method), config))
        return real(ckpt, buf, method, config)

    monkeypatch.setattr(bench.paper.online, "retrain", spy)
    given = RetrainConfig(lr=1e-3)
    # One overseer model is enough here (and fast): the online scenario's own list.
    settings = replace(settings, online=replace(settings.online, overseer_models=("conservative",)))
    out = run_online(0, checkpoint, settings, given)
    assert list(out["overseers"]) == list(settings.online.overseer_models)
    every = settings.online.retrain_every
    for rec in out["overseers"].values():
        for arm in ("spar_h", "default"):
            for sortie in rec[arm]["sorties"]:
                flags = sortie["intervened"]
                windows = [flags[i : i + every] for i in range(0, len(flags), every)]
                assert sortie["retrains"] == sum(any(w) for w in windows)
        assert rec["novice"]["retrains"] == 0
        assert rec["spar_h"]["retrains"] > 0
        # Same starts, same first proposals: the arms only diverge after the first retrain.
        a, b = rec["spar_h"]["sorties"][0], rec["novice"]["sorties"][0]
        assert a["xy"][:every] == b["xy"][:every]
        last = rec["novice"]["sorties"][-2:]
        assert rec["novice"]["last_two_sorties_rate"] == sum(
            s["interventions"] for s in last
        ) / sum(s["steps"] for s in last)
    # SPAR-H retrains with the config the bench was given, the product default with its own.
    assert {c for m, c in configs if m == "SPAR-H"} == {given}
    assert {c for m, c in configs if m == "SPAR-Q"} == {product_default_config()}


def _record_overseers(monkeypatch, module) -> list[OverseerConfig]:
    """Every OverseerConfig of the overseers the module builds (through make_overseer)."""
    configs: list[OverseerConfig] = []
    real = bench.paper.protocol.make_overseer

    def recording(*args, **kwargs):
        overseer = real(*args, **kwargs)
        configs.append(overseer.config)
        return overseer

    monkeypatch.setattr(module, "make_overseer", recording)
    return configs


def test_default_settings_give_the_default_overseer():
    # What keeps results.json unchanged by the option: the default is OverseerConfig().
    assert ProtocolSettings().overseer_config() == OverseerConfig()
    assert quick_settings().overseer_config() == OverseerConfig()


def test_mistake_rate_reaches_every_hitl_overseer(checkpoint, settings, hitl, monkeypatch):
    configs = _record_overseers(monkeypatch, bench.paper.protocol)
    imperfect = replace(settings, overseer_mistake_rate=1.0, overseer_mistake_kind="miss")
    data = collect_hitl(0, checkpoint, imperfect)
    assert len(configs) == len(data.ics) + 1 == 6  # five episodes and the unfitted one
    assert all(c.mistake_rate == 1.0 and c.mistake_kind == "miss" for c in configs)
    # An overseer that misses every needed intervention never steps in; the perfect one
    # does on the same seed.
    assert data.buffer.n_interventions == 0 < hitl.buffer.n_interventions
    assert data.table != hitl.table


def test_mistake_rate_reaches_every_online_overseer(checkpoint, settings, monkeypatch):
    configs = _record_overseers(monkeypatch, bench.paper.online)
    imperfect = replace(settings, overseer_mistake_rate=1.0, overseer_mistake_kind="miss")
    out = run_online(0, checkpoint, imperfect, RetrainConfig())
    assert list(out["overseers"]) == ["conservative", "attentive"]
    assert settings.online is not None
    # every arm, every sortie, every overseer model
    n_arms = len(bench.paper.online.ONLINE_ARMS)  # 4 since issue 19: + default with queries
    assert len(configs) == n_arms * settings.online.n_sorties * len(settings.overseer_models)
    assert all(c.mistake_rate == 1.0 and c.mistake_kind == "miss" for c in configs)
    for rec in out["overseers"].values():
        for arm in ("spar_h", "default", "novice"):
            assert rec[arm]["interventions"] == 0 and rec[arm]["retrains"] == 0


def test_attentive_overseer_corrects_more_and_labels_every_step(checkpoint, settings, hitl):
    attentive = collect_hitl(0, checkpoint, settings, "attentive")
    assert attentive.overseer_model == "attentive"
    # Same novice, same streams: the attentive model adds its "clearly worse" overrides.
    assert attentive.buffer.n_interventions > hitl.buffer.n_interventions
    assert attentive.labels is not None
    assert [len(lab) for lab in attentive.labels] == [len(e) for e in attentive.buffer.episodes]
    # An override is the overseer's best action, which is also the step's label.
    for ep, lab in zip(attentive.buffer.episodes, attentive.labels, strict=True):
        for step, best in zip(ep, lab, strict=True):
            if step.intervened:
                assert step.human_action == best
    unlabelled = collect_hitl(0, checkpoint, settings, "conservative", record_labels=False)
    assert unlabelled.labels is None and unlabelled.table == hitl.table


def test_truncation_keeps_the_steps_up_to_the_nth_intervention(hitl):
    total = hitl.buffer.n_interventions
    cut = truncate_after_interventions(hitl.buffer, 2)
    assert cut.n_interventions == 2 and cut.episodes[-1][-1].intervened
    flat, kept = list(hitl.buffer.steps()), list(cut.steps())
    assert kept == flat[: len(kept)]
    assert truncate_after_interventions(hitl.buffer, total + 5).n_steps == hitl.buffer.n_steps


def test_sample_efficiency_and_ceilings_fly_the_same_ics(hitl, checkpoint, settings):
    two = replace(settings, eval_episodes=2)
    res = run_method(hitl, "IWR", checkpoint, two, RetrainConfig())
    total = hitl.buffer.n_interventions
    cuts = res["sample_efficiency"]
    assert cuts["episodes"] == two.extra_eval_episodes == 1
    assert set(cuts["rewards"]) == {str(b) for b in settings.intervention_budgets if b < total}
    assert all(len(v) == 5 for v in cuts["rewards"].values())
    # Every episode of evaluation 2 is kept: its mean is the final reward, and its first
    # episode is what an evaluation at one episode flies (the same first stream).
    eps = res["final_episodes"]
    assert [len(e) for e in eps] == [2] * 5
    assert res["final"] == pytest.approx([float(np.mean(e)) for e in eps])
    one = run_method(hitl, "IWR", checkpoint, replace(two, eval_episodes=1), RetrainConfig())
    assert [e[0] for e in eps] == pytest.approx(one["final"])
    assert "sample_efficiency" not in run_method(
        hitl, "IWR", checkpoint, settings, RetrainConfig(), False
    )
    nov = evaluate_novice(hitl, checkpoint, two)
    assert nov["ics"] == pytest.approx([float(np.mean(e)) for e in nov["ics_episodes"]])
    ceil = run_ceilings(hitl, checkpoint, settings)
    assert ceil.pop("episodes") == settings.extra_eval_episodes
    assert set(ceil) == {"overseer_alone", "bc_frozen", "bc_unfrozen", "bc_frozen_budget"}
    for key in ("overseer_alone", "bc_frozen", "bc_unfrozen"):
        assert len(ceil[key]["final"]) == 5 and len(ceil[key]["heldout"]) == 5
    # The overseer's flights also say how they ended: one ending per IC.
    ends = ceil["overseer_alone"]["end_reasons"]
    assert sum(ends["final"].values()) == sum(ends["heldout"].values()) == 5
    assert set(ends["final"]) | set(ends["heldout"]) <= {r.value for r in EndReason}
    # Label-matched BC: one run per sample-efficiency budget (even above the buffer's
    # interventions: labels are drawn from every step), each on the same five ICs.
    assert set(ceil["bc_frozen_budget"]) == {str(b) for b in settings.intervention_budgets}
    assert all(len(v) == 5 for v in ceil["bc_frozen_budget"].values())
    assert ceil["bc_frozen"]["labels"] == hitl.buffer.n_steps
    with pytest.raises(ValueError, match="record_labels"):
        run_ceilings(replace(hitl, labels=None), checkpoint, settings)


def test_approved_label_agreement_compares_the_motion_flown(hitl, checkpoint, settings):
    from bench.paper.protocol import approved_label_agreement
    from core.actions import ActionSwitches, effective_action

    switches = make_env(hitl.river_seed, settings).config.switches
    assert switches.first_branch_wins  # the default, where raw actions mislead
    assert hitl.approved_label_agreement is not None
    assert 0.0 <= hitl.approved_label_agreement <= 1.0
    assert approved_label_agreement(hitl.buffer, hitl.labels, switches) == pytest.approx(
        hitl.approved_label_agreement
    )
    flown = [[s.executed_action for s in ep] for ep in hitl.buffer.episodes]
    assert approved_label_agreement(hitl.buffer, flown, switches) == 1.0
    # The one-branch motion of each flown action, as a label: raw actions differ wherever
    # the proposal set more than one branch, the motions never do.
    motions = [[effective_action(a, switches) for a in ep] for ep in flown]
    assert approved_label_agreement(hitl.buffer, motions, switches) == 1.0
    raw_differs = motions != flown
    both_off = ActionSwitches(block_backward=False, first_branch_wins=False)
    if raw_differs:  # with the switches off, the raw action is the motion
        raw = approved_label_agreement(hitl.buffer, motions, both_off)
        assert raw is not None and raw < 1.0
    # Every approved step gets a label that flies another motion: none agree.
    other = [[(1, 1, 1, 1) if m != (1, 1, 1, 1) else (0, 1, 1, 1) for m in ep] for ep in motions]
    assert approved_label_agreement(hitl.buffer, other, switches) == 0.0
    with pytest.raises(ValueError, match="labels for an episode"):
        approved_label_agreement(hitl.buffer, [ep[:-1] for ep in flown], switches)
