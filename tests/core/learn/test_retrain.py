"""retrain(): gradient routing, frozen encoder, each method lowering its loss, no-ops."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import pytest
import torch

from core.buffer import HitlBuffer, HitlStep
from core.learn import (
    EmptyBufferError,
    Method,
    RetrainConfig,
    RetrainConfigError,
    RetrainDivergedError,
    UnknownMethodError,
    build_batch,
    retrain,
)
from core.learn import losses as L
from core.learn.holdout import holdout_mask
from core.learn.retrain_types import EpochReport
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import (
    CheckpointError,
    CheckpointMeta,
    load_checkpoint,
    save_checkpoint,
)
from tests.exact import raises_exactly

from .buffers import make_buffer

FAST = RetrainConfig(lr=1e-2, epochs=8)


@pytest.fixture
def net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig(latent_dim=32, policy_hidden=32, reward_hidden=32))


def _params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def _grads_after(net: RiverNet, loss_of: str) -> dict[str, bool]:
    """Which parts get a gradient from one loss, z computed with the frozen GRU."""
    bt = build_batch(make_buffer(), net.cfg)
    with torch.no_grad():
        z, _ = net.encode(bt.obs, bt.prev_actions)
        ref = net.policy_logits(z)
    net.zero_grad(set_to_none=True)
    logits = net.policy_logits(z)
    if loss_of == "spar_p":
        loss = L.spar_p_loss(
            net.log_prob(logits, bt.human), net.log_prob(logits, bt.agent), bt.pref
        )
    elif loss_of == "spar_r":
        loss = L.spar_r_loss(net.reward(z, bt.human), net.reward(z, bt.agent), bt.pref)
    else:
        with torch.no_grad():
            adv = L.standardise_per_episode(
                L.reward_to_go(net.reward(z, bt.executed), bt.valid, 0.99, 5), bt.valid
            )
        logp = net.log_prob(logits, bt.executed)
        kl = L.categorical_kl(logits, ref)
        loss = L.focops_loss(logp, logp.detach(), kl, adv, bt.valid & ~bt.intervened, 0.05, 1.5)
    loss.backward()

    def touched(m: torch.nn.Module) -> bool:
        return any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in m.parameters())

    return {
        "encoder": touched(net.encoder),
        "policy": touched(net.policy_head),
        "reward": touched(net.reward_head),
    }


def test_gradient_routing(net: RiverNet) -> None:
    assert _grads_after(net, "spar_p") == {"encoder": False, "policy": True, "reward": False}
    assert _grads_after(net, "spar_r") == {"encoder": False, "policy": False, "reward": True}
    assert _grads_after(net, "focops") == {"encoder": False, "policy": True, "reward": False}


def test_encoder_bit_identical_heads_changed(net: RiverNet) -> None:
    enc, pol, rew = _params(net.encoder), _params(net.policy_head), _params(net.reward_head)
    (new, _), stats = retrain((net, CheckpointMeta()), make_buffer(), "SPAR-H", FAST)
    assert _same(enc, _params(new.encoder))
    assert not _same(pol, _params(new.policy_head))
    assert not _same(rew, _params(new.reward_head))
    # the input checkpoint is untouched (a runner may still be flying it)
    assert _same(pol, _params(net.policy_head)) and _same(rew, _params(net.reward_head))
    assert all(p.requires_grad for p in new.encoder.parameters())
    assert stats.noop_reason is None and len(stats.loss_per_epoch) == FAST.epochs


@pytest.mark.parametrize(
    ("method", "reward_moves"),
    [
        (Method.SPAR_P, False),
        (Method.SPAR_D, False),
        (Method.IWR, False),
        (Method.HG_DAGGER, False),
        (Method.COACH, False),
        (Method.SPAR_R, True),
    ],
)
def test_heads_each_method_reaches(net: RiverNet, method: Method, reward_moves: bool) -> None:
    rew = _params(net.reward_head)
    cfg = RetrainConfig(lr=1e-2, epochs=3, steps_per_epoch=2)
    (new, _), _ = retrain((net, CheckpointMeta()), make_buffer(), method, cfg)
    assert _same(rew, _params(new.reward_head)) != reward_moves
    assert not _same(_params(net.policy_head), _params(new.policy_head))


@pytest.mark.parametrize("method", [m for m in Method if m is not Method.SPAR_D])
def test_each_method_lowers_its_loss(net: RiverNet, method: Method) -> None:
    _, stats = retrain((net, CheckpointMeta()), make_buffer(), method, FAST)
    losses = stats.loss_per_epoch
    assert all(math.isfinite(x) for x in losses)
    assert losses[-1] < losses[0], losses


def test_spar_d_lowers_dpo_loss_against_the_parent(net: RiverNet) -> None:
    buf = make_buffer()
    (new, _), stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_D, FAST)
    bt = build_batch(buf, net.cfg)
    with torch.no_grad():
        z, _ = net.encode(bt.obs, bt.prev_actions)
        ref, cur = net.policy_logits(z), new.policy_logits(z)
        loss = L.spar_d_loss(
            new.log_prob(cur, bt.human),
            new.log_prob(cur, bt.agent),
            net.log_prob(ref, bt.human),
            net.log_prob(ref, bt.agent),
            bt.pref,
            1.0,
        )
    assert loss.item() < math.log(2.0) - 1e-3
    # the reference is refreshed at each epoch: the first step of every epoch scores log 2
    assert stats.policy_loss_per_epoch == pytest.approx([math.log(2.0)] * FAST.epochs)


def test_preference_accuracy_rises(net: RiverNet) -> None:
    cfg = RetrainConfig(lr=1e-2, epochs=30)
    _, p = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_P, cfg)
    assert p.policy_pref_acc_before is not None and p.policy_pref_acc_after is not None
    assert p.policy_pref_acc_after > p.policy_pref_acc_before
    assert p.policy_pref_acc_after == 1.0
    assert p.reward_pref_acc_after == p.reward_pref_acc_before  # reward head untouched
    _, r = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, cfg)
    assert r.reward_pref_acc_after == 1.0 and r.reward_pref_acc_before != 1.0
    assert r.gate_acceptance is not None and 0 < r.gate_acceptance <= 1
    assert r.kl > 0


def test_gate_switch(net: RiverNet) -> None:
    # a tiny eta and a big step: after the first step some states exceed it, not all
    cfg = RetrainConfig(lr=5e-2, epochs=6, eta=2e-3)
    _, per_state = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, cfg)
    cfg_b = RetrainConfig(lr=5e-2, epochs=6, eta=2e-3, batch_mean_gate=True)
    _, batch = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, cfg_b)
    assert per_state.gate_acceptance is not None and batch.gate_acceptance is not None
    assert per_state.gate_acceptance < 1.0
    # the batch gate is all-or-nothing per step: acceptance is a multiple of 1 / epochs
    assert (batch.gate_acceptance * 6) == pytest.approx(round(batch.gate_acceptance * 6))


def test_meta_lineage_and_round_trip(net: RiverNet, tmp_path: Path) -> None:
    parent = tmp_path / "parent.ckpt"
    sha = save_checkpoint(parent, net, CheckpointMeta(method="pretrain"))
    buf = make_buffer()
    (new, meta), stats = retrain(parent, buf, "spar_h", RetrainConfig(epochs=2))
    assert meta.method == "SPAR-H" and meta.parent_sha256 == sha
    assert meta.hyperparams["epochs"] == 2 and meta.hyperparams["eta"] == 0.05
    assert meta.data["n_steps"] == buf.n_steps == stats.n_steps
    assert meta.data["n_interventions"] == buf.n_interventions
    assert meta.data["n_preferences"] == buf.n_preferences
    child = tmp_path / "child.ckpt"
    save_checkpoint(child, new, meta)
    again, meta2 = load_checkpoint(child)
    assert meta2.parent_sha256 == sha and meta2.metrics["kl"] == pytest.approx(stats.kl)
    assert all(torch.equal(a, b) for a, b in zip(again.parameters(), new.parameters(), strict=True))


def test_empty_pref_set(net: RiverNet) -> None:
    buf = make_buffer(intervene_every=None)
    for method in (Method.SPAR_P, Method.SPAR_D):
        (new, _), stats = retrain((net, CheckpointMeta()), buf, method, FAST)
        assert stats.noop_reason is not None and "no preference pair" in stats.noop_reason
        assert _same(_params(net), _params(new)) and stats.loss_per_epoch == []
        assert stats.policy_pref_acc_before is None
    # SPAR-H: BT terms skipped, FOCOPS still runs under the unchanged R_phi
    (new, _), stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_H, FAST)
    assert stats.noop_reason is None
    assert any("SPAR-P" in s for s in stats.skipped_terms)
    assert any("reward BT" in s for s in stats.skipped_terms)
    assert _same(_params(net.reward_head), _params(new.reward_head))
    assert not _same(_params(net.policy_head), _params(new.policy_head))


def test_no_intervened_steps(net: RiverNet) -> None:
    buf = make_buffer(intervene_every=None)
    for method in (Method.IWR, Method.HG_DAGGER):
        (new, _), stats = retrain((net, CheckpointMeta()), buf, method, FAST)
        assert stats.noop_reason is not None and "no intervened step" in stats.noop_reason
        assert _same(_params(net), _params(new))
    # COACH still has its weak positives on approved steps
    (new, _), stats = retrain((net, CheckpointMeta()), buf, Method.COACH, FAST)
    assert stats.noop_reason is None
    assert not _same(_params(net.policy_head), _params(new.policy_head))


def test_all_intervened_skips_focops(net: RiverNet) -> None:
    buf = make_buffer(intervene_every=1)
    _, stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_H, FAST)
    assert any("FOCOPS" in s for s in stats.skipped_terms) and stats.gate_acceptance is None


def test_coach_recorded_labels_override(net: RiverNet) -> None:
    buf = make_buffer(intervene_every=None)
    ep = buf.episodes[0]
    buf.episodes[0] = [replace(s, label=-1.0) for s in ep]  # annotator: all bad
    flagged = retrain((net, CheckpointMeta()), buf, Method.COACH, FAST)[1].loss_per_epoch[0]
    plain = retrain(
        (net, CheckpointMeta()), buf, Method.COACH, RetrainConfig(coach_use_labels=False)
    )[1].loss_per_epoch[0]
    assert flagged != pytest.approx(plain)


def test_bad_input(net: RiverNet, tmp_path: Path) -> None:
    with pytest.raises(EmptyBufferError):
        retrain((net, CheckpointMeta()), HitlBuffer(), Method.SPAR_H)
    with pytest.raises(UnknownMethodError, match="valid names"):
        retrain((net, CheckpointMeta()), make_buffer(), "PPO")
    with pytest.raises(RetrainConfigError, match="epochs"):
        RetrainConfig(epochs=0)
    with pytest.raises(RetrainConfigError, match="gamma"):
        RetrainConfig(gamma=1.5)
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a SPAR checkpoint"):
        retrain(bad, make_buffer(), Method.SPAR_H)
    with pytest.raises(TypeError):
        retrain((torch.nn.Linear(2, 2), CheckpointMeta()), make_buffer(), Method.SPAR_H)  # type: ignore[arg-type]


def test_spar_h_decomposes_into_its_paths(net: RiverNet) -> None:
    buf, meta = make_buffer(), CheckpointMeta()
    (h0, _), _ = retrain((net, meta), buf, Method.SPAR_H, replace(FAST, alpha=0.0))
    (p, _), _ = retrain((net, meta), buf, Method.SPAR_P, FAST)
    (r, _), _ = retrain((net, meta), buf, Method.SPAR_R, FAST)
    (h1, _), _ = retrain((net, meta), buf, Method.SPAR_H, FAST)
    # alpha = 0 leaves only the SPAR-P term on the policy; the reward BT is SPAR-R's
    assert _same(_params(h0.policy_head), _params(p.policy_head))
    assert _same(_params(h1.reward_head), _params(r.reward_head))
    # with alpha = 1 the FOCOPS path moves the policy too
    assert not _same(_params(h1.policy_head), _params(p.policy_head))
    assert not _same(_params(h1.policy_head), _params(r.policy_head))


def test_divergence_is_a_clear_error(net: RiverNet) -> None:
    with torch.no_grad():
        cast(torch.nn.Linear, net.policy_head[2]).bias.fill_(float("nan"))
    with pytest.raises(RetrainDivergedError, match="SPAR-P policy loss is nan at epoch 1"):
        retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_P, FAST)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"holdout_fraction": 1.0}, "holdout_fraction must be in [0, 1), got 1.0"),
        ({"holdout_fraction": -0.1}, "holdout_fraction must be in [0, 1), got -0.1"),
        ({"epochs": 0}, "epochs must be an int >= 1, got 0"),
        ({"k": True}, "k must be an int >= 1, got True"),
        ({"steps_per_epoch": 1.5}, "steps_per_epoch must be an int >= 1, got 1.5"),
        ({"patience": -2}, "patience must be an int >= 1, got -2"),
        ({"beta": 0.0}, "beta must be > 0, got 0.0"),
        ({"eta": -1e-3}, "eta must be > 0, got -0.001"),
        ({"lam": 0}, "lam must be > 0, got 0"),
        ({"lr": 0.0}, "lr must be > 0, got 0.0"),
        ({"eps": 0.0}, "eps must be > 0, got 0.0"),
        ({"gamma": 1.01}, "gamma must be in [0, 1], got 1.01"),
        ({"gamma": -0.5}, "gamma must be in [0, 1], got -0.5"),
        ({"alpha": -1.0}, "alpha must be >= 0, got -1.0"),
    ],
)
def test_a_bad_retrain_setting_says_exactly_which_and_why(overrides, message) -> None:
    with raises_exactly(RetrainConfigError, message):
        RetrainConfig(**overrides)


def test_the_edges_of_each_retrain_setting_are_allowed() -> None:
    edges = RetrainConfig(holdout_fraction=0.0, epochs=1, k=1, gamma=0.0, alpha=0.0, patience=1)
    assert edges.to_dict()["holdout_fraction"] == 0.0
    assert RetrainConfig(gamma=1.0).to_dict() == {**RetrainConfig().to_dict(), "gamma": 1.0}
    assert RetrainConfig().to_dict() == {
        "alpha": 1.0,
        "beta": 1.0,
        "gamma": 0.99,
        "eta": 0.05,
        "lam": 1.5,
        "epochs": 10,
        "k": 5,
        "lr": 3e-4,
        "zeta": 0.1,
        "batch_mean_gate": False,
        "steps_per_epoch": 1,
        "eps": 1e-8,
        "coach_use_labels": True,
        "holdout_fraction": 0.2,
        "patience": 3,
        "q_pref_weight": 1.0,
        "q_anchor_weight": 0.1,
        "q_max_labels": 512,
        "q_max_approvals": 256,
        "q_focops": False,
        "q_mirror": False,
    }


# --- what one retrain reports, and the paths mutation testing found untested ----------


def _step(rng: np.random.Generator, kind: str, done: bool = False) -> HitlStep:
    """'a' approved, 'p' an override with another action (in D_pref), 's' an override
    that repeats the agent's action (intervened, not in D_pref); 'x' after it: excluded."""
    agent = (int(rng.integers(0, 3)), int(rng.integers(0, 3)), 0, int(rng.integers(0, 3)))
    human = None
    if kind[0] == "p":
        human = (agent[0], agent[1], 1, agent[3])
    elif kind[0] == "s":
        human = agent
    return HitlStep(
        obs=rng.integers(0, 2, 256).astype(np.uint8),
        agent_action=agent,
        human_action=human,
        executed_action=human or agent,
        intervened=human is not None,
        excluded=kind.endswith("x"),
        done=done,
    )


def _buffer_of(*episodes: str, seed: int = 1) -> HitlBuffer:
    """A buffer from step kinds, one string of space-separated kinds per episode."""
    rng = np.random.default_rng(seed)
    buf = HitlBuffer()
    for ep in episodes:
        kinds = ep.split()
        buf.append_episode([_step(rng, k, i == len(kinds) - 1) for i, k in enumerate(kinds)])
    return buf


def test_stats_and_meta_count_the_batch_and_keep_every_scalar(net: RiverNet) -> None:
    buf = make_buffer()
    bt = build_batch(buf, net.cfg)
    start = time.perf_counter()
    (_, meta), stats = retrain((net, CheckpointMeta()), buf, "spar-h", RetrainConfig(epochs=2))
    elapsed = time.perf_counter() - start
    assert (stats.method, stats.n_episodes, stats.n_steps) == ("SPAR-H", 3, 18)
    assert (stats.n_interventions, stats.n_preferences) == (6, 6)
    assert meta.data == {
        "n_episodes": 3,
        "n_steps": 18,
        "n_interventions": 6,
        "n_preferences": 6,
        "fingerprint": bt.fingerprint,
    }
    per_epoch = {"loss_per_epoch", "policy_loss_per_epoch", "reward_loss_per_epoch"}
    assert meta.metrics == {k: v for k, v in stats.to_dict().items() if k not in per_epoch}
    assert 0 < stats.seconds <= elapsed


def test_a_prebuilt_batch_trains_like_its_buffer(net: RiverNet) -> None:
    buf = make_buffer()
    (a, _), _ = retrain((net, CheckpointMeta()), buf, Method.SPAR_H, FAST)
    (b, _), _ = retrain((net, CheckpointMeta()), build_batch(buf, net.cfg), Method.SPAR_H, FAST)
    assert _same(_params(a), _params(b))


def test_a_bad_checkpoint_pair_says_what_is_expected(net: RiverNet) -> None:
    message = "checkpoint must be a path or a (RiverNet, CheckpointMeta) pair"
    with raises_exactly(TypeError, message):
        retrain((net, {"method": "x"}), make_buffer(), Method.SPAR_H)  # type: ignore[arg-type]


def test_a_diverged_reward_loss_names_itself_and_the_epoch(net: RiverNet) -> None:
    with torch.no_grad():
        cast(torch.nn.Linear, net.reward_head[2]).bias.fill_(float("inf"))
    with raises_exactly(
        RetrainDivergedError,
        "SPAR-R reward BT is nan at epoch 1; lower lr or check the data",
    ):
        retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, FAST)


_NO_SPAR_P = "SPAR-P: empty D_pref"


@pytest.mark.parametrize(
    ("method", "episodes", "skipped"),
    [
        (Method.SPAR_H, ("a a p", "a p a"), []),
        (Method.SPAR_P, ("a a p", "a p a"), []),
        (Method.COACH, ("a a a", "a a"), []),
        (Method.SPAR_H, ("a a s", "a s"), ["SPAR-R reward BT: empty D_pref", _NO_SPAR_P]),
        (Method.SPAR_R, ("a a s", "a s"), ["SPAR-R reward BT: empty D_pref"]),
        (Method.SPAR_H, ("p p", "p s"), ["FOCOPS: no approved (m=0) step"]),
        (Method.SPAR_R, ("p ax", "s p"), ["FOCOPS: no approved (m=0) step"]),
    ],
)
def test_skipped_terms_name_exactly_what_had_no_data(
    net: RiverNet, method: Method, episodes: tuple[str, ...], skipped: list[str]
) -> None:
    _, stats = retrain((net, CheckpointMeta()), _buffer_of(*episodes), method, FAST)
    assert stats.noop_reason is None and stats.skipped_terms == skipped


@pytest.mark.parametrize(
    ("episodes", "noop"),
    [
        (("s s", "s"), True),  # neither a preference pair nor an approved step
        (("s ax", "s ax"), True),  # the approved steps are excluded
        (("s p", "s"), False),  # one preference pair: the reward BT runs
        (("s a", "s"), False),  # one approved step: FOCOPS runs
    ],
)
def test_spar_r_has_nothing_to_learn_only_without_pairs_and_approved_steps(
    net: RiverNet, episodes: tuple[str, ...], noop: bool
) -> None:
    (new, _), stats = retrain((net, CheckpointMeta()), _buffer_of(*episodes), Method.SPAR_R, FAST)
    assert (stats.noop_reason is not None) == noop
    if noop:
        assert stats.noop_reason == "SPAR-R: neither a preference pair nor an approved (m=0) step"
    assert _same(_params(net), _params(new)) == noop


def test_a_single_preference_pair_trains_the_reward(net: RiverNet) -> None:
    (new, _), stats = retrain((net, CheckpointMeta()), _buffer_of("a a p", "a a"), "SPAR-R", FAST)
    assert stats.n_preferences == 1 and stats.skipped_terms == []
    assert not _same(_params(net.reward_head), _params(new.reward_head))


def test_spar_h_without_approved_steps_updates_the_policy_as_spar_p(net: RiverNet) -> None:
    buf = make_buffer(intervene_every=1)
    (h, _), _ = retrain((net, CheckpointMeta()), buf, Method.SPAR_H, FAST)
    (p, _), _ = retrain((net, CheckpointMeta()), buf, Method.SPAR_P, FAST)
    assert _same(_params(h.policy_head), _params(p.policy_head))


def test_hg_dagger_first_loss_is_the_nll_of_valid_takeovers_only(net: RiverNet) -> None:
    buf = _buffer_of("a p s a", "px a p", "a a s")
    _, stats = retrain((net, CheckpointMeta()), buf, Method.HG_DAGGER, FAST)
    bt = build_batch(buf, net.cfg)
    with torch.no_grad():
        z, _ = net.encode(bt.obs, bt.prev_actions)
        nll = -net.log_prob(net.policy_logits(z), bt.human)
    takeovers = bt.intervened & bt.valid
    assert int(takeovers.sum()) == 4
    assert stats.policy_loss_per_epoch[0] == pytest.approx(float(nll[takeovers].mean()), 1e-6)


@pytest.mark.parametrize("head", ["policy_head", "reward_head"])
def test_the_first_adam_step_of_each_head_is_the_configured_lr(net: RiverNet, head: str) -> None:
    # Adam's first step moves every weight with a gradient by lr (to within its eps)
    lr = 1e-4
    cfg = RetrainConfig(lr=lr, epochs=1)
    (new, _), _ = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_H, cfg)
    before, after = _params(getattr(net, head)), _params(getattr(new, head))
    step = max(float((a - b).abs().max()) for a, b in zip(after, before, strict=True))
    assert step == pytest.approx(lr, rel=1e-2)


def test_an_epoch_is_steps_per_epoch_full_batch_steps(net: RiverNet) -> None:
    # SPAR-H has no per-epoch refresh: 1 epoch of 2 steps = 2 epochs of 1 step, and the
    # epoch's losses are the mean of its steps' (both terms nonzero from the first step)
    buf = make_buffer()
    (two_steps, _), one = retrain(
        (net, CheckpointMeta()), buf, Method.SPAR_H, replace(FAST, epochs=1, steps_per_epoch=2)
    )
    (two_epochs, _), per_step = retrain(
        (net, CheckpointMeta()), buf, Method.SPAR_H, replace(FAST, epochs=2)
    )
    assert min(per_step.policy_loss_per_epoch + per_step.reward_loss_per_epoch) > 0.1
    assert _same(_params(two_steps), _params(two_epochs))
    assert one.reward_loss_per_epoch == pytest.approx([sum(per_step.reward_loss_per_epoch) / 2])
    assert one.policy_loss_per_epoch == pytest.approx([sum(per_step.policy_loss_per_epoch) / 2])
    assert one.loss_per_epoch == pytest.approx(
        [one.policy_loss_per_epoch[0] + one.reward_loss_per_epoch[0]]
    )
    assert per_step.loss_per_epoch == pytest.approx(
        [
            p + r
            for p, r in zip(
                per_step.policy_loss_per_epoch, per_step.reward_loss_per_epoch, strict=True
            )
        ]
    )


# eta between the states' KLs after a few steps: the per-state gate shuts some, not all
GATED = RetrainConfig(lr=1e-2, epochs=6, eta=0.1)


def test_on_epoch_hears_every_epoch_as_the_stats_record_it(net: RiverNet) -> None:
    reports: list[EpochReport] = []
    _, stats = retrain(
        (net, CheckpointMeta()), make_buffer(), Method.SPAR_R, GATED, on_epoch=reports.append
    )
    assert [r.epoch for r in reports] == [1, 2, 3, 4, 5, 6]
    assert {r.epochs for r in reports} == {6}
    assert [r.loss for r in reports] == stats.loss_per_epoch
    assert [r.policy_loss for r in reports] == stats.policy_loss_per_epoch
    assert [r.reward_loss for r in reports] == stats.reward_loss_per_epoch
    assert reports[0].kl > 0 and reports[-1].kl == pytest.approx(stats.kl)
    # each epoch's own gate share (KL = 0 before the first step: all open), and their
    # mean is the whole retrain's
    gates = [r.gate_acceptance for r in reports]
    assert gates[0] == 1.0 and all(g is not None and g < 1.0 for g in gates[3:])
    assert sum(g for g in gates if g is not None) / 6 == pytest.approx(stats.gate_acceptance)
    assert reports[0].to_dict() == {
        "epoch": 1,
        "epochs": 6,
        "loss": stats.loss_per_epoch[0],
        "policy_loss": stats.policy_loss_per_epoch[0],
        "reward_loss": stats.reward_loss_per_epoch[0],
        "kl": reports[0].kl,
        "gate_acceptance": 1.0,
    }


def test_on_epoch_without_focops_has_no_gate_and_its_exception_stops_the_retrain(
    net: RiverNet,
) -> None:
    heard: list[EpochReport] = []

    def cancel(report: EpochReport) -> None:
        heard.append(report)
        if report.epoch == 2:
            raise RuntimeError("job cancelled")

    with pytest.raises(RuntimeError, match="job cancelled"):
        retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_P, FAST, on_epoch=cancel)
    assert [(r.epoch, r.gate_acceptance, r.reward_loss) for r in heard] == [
        (1, None, 0.0),
        (2, None, 0.0),
    ]


def test_the_batch_mean_gate_opens_or_shuts_a_step_whole(net: RiverNet) -> None:
    reports: list[EpochReport] = []
    batch_cfg = replace(GATED, batch_mean_gate=True)
    (batch, _), _ = retrain(
        (net, CheckpointMeta()), make_buffer(), Method.SPAR_R, batch_cfg, on_epoch=reports.append
    )
    assert [r.gate_acceptance for r in reports] == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0]
    (per_state, _), _ = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, GATED)
    assert not _same(_params(batch.policy_head), _params(per_state.policy_head))


def test_eps_is_the_standardisation_eps(net: RiverNet) -> None:
    # a huge eps shrinks every advantage towards 0: the FOCOPS update changes
    (plain, _), _ = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_R, GATED)
    (flat, _), _ = retrain(
        (net, CheckpointMeta()), make_buffer(), Method.SPAR_R, replace(GATED, eps=1e3)
    )
    assert not _same(_params(plain.policy_head), _params(flat.policy_head))


def test_holdout_mask_picks_every_kth_valid_intervened_step_in_buffer_order() -> None:
    # candidates (intervened and not excluded), in order: (0,0) (0,2) (0,3) (1,1) (1,2) (2,1)
    bt = build_batch(_buffer_of("p a s p", "px p s", "a p"), RiverNetConfig())

    def at(*cells: tuple[int, int]) -> torch.Tensor:
        mask = torch.zeros(3, 4, dtype=torch.bool)
        for i, t in cells:
            mask[i, t] = True
        return mask

    assert torch.equal(holdout_mask(bt, 0.5), at((0, 2), (1, 1), (2, 1)))  # ranks 1, 3, 5
    assert torch.equal(holdout_mask(bt, 1 / 3), at((0, 3), (2, 1)))  # ranks 2, 5
    assert torch.equal(holdout_mask(bt, 0.0), at())
    assert torch.equal(holdout_mask(bt, 0.9), at((0, 2), (0, 3), (1, 1), (1, 2), (2, 1)))


HOLD = RetrainConfig(lr=5e-2, epochs=12, patience=2)  # improves, then stops early


def _holdout_nll(net: RiverNet, buf: HitlBuffer, fraction: float) -> tuple[int, float]:
    bt = build_batch(buf, net.cfg)
    hold = holdout_mask(bt, fraction)
    with torch.no_grad():
        z, _ = net.encode(bt.obs, bt.prev_actions)
        nll = -net.log_prob(net.policy_logits(z), bt.human)
    return int(hold.sum()), float(nll[hold].mean())


def test_spar_ha_holds_out_steps_and_scores_the_incoming_weights_on_them(net: RiverNet) -> None:
    buf = make_buffer(lengths=(6, 5, 7, 6, 6))  # 10 interventions: 2 held out
    _, stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_HA, HOLD)
    n, nll = _holdout_nll(net, buf, HOLD.holdout_fraction)
    assert stats.holdout_steps == n == 2
    assert stats.holdout_nll_before == pytest.approx(nll, rel=1e-6)
    assert stats.gate_acceptance is not None


def test_spar_ha_stops_patience_epochs_after_its_best_and_returns_that_epoch(
    net: RiverNet,
) -> None:
    buf = make_buffer()
    (new, _), stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_HA, HOLD)
    kept = stats.kept_epoch
    assert isinstance(kept, int) and kept >= 1
    assert len(stats.loss_per_epoch) == kept + HOLD.patience < HOLD.epochs
    assert stats.holdout_nll_kept == pytest.approx(_holdout_nll(new, buf, 0.2)[1], rel=1e-6)
    before, kept_nll = stats.holdout_nll_before, stats.holdout_nll_kept
    assert before is not None and kept_nll is not None and kept_nll < before
    # the same retrain cut at the kept epoch ends with the very heads returned
    (cut, _), cut_stats = retrain(
        (net, CheckpointMeta()), buf, Method.SPAR_HA, replace(HOLD, epochs=kept)
    )
    assert cut_stats.kept_epoch == kept
    assert _same(_params(cut), _params(new))


def test_spar_ha_without_improvement_keeps_the_incoming_heads(net: RiverNet) -> None:
    # a step far below float32 resolution: every epoch scores exactly the incoming score
    cfg = RetrainConfig(lr=1e-30, epochs=10, patience=3)
    (new, _), stats = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_HA, cfg)
    assert stats.kept_epoch == 0 and len(stats.loss_per_epoch) == 3
    assert stats.holdout_nll_kept == stats.holdout_nll_before
    assert _same(_params(net), _params(new))


def test_spar_ha_held_out_steps_leave_every_loss(net: RiverNet) -> None:
    # training with a hold-out = training without one on a buffer where those steps are
    # excluded, epoch for epoch until early stopping ends the first
    buf = make_buffer()
    _, held = retrain((net, CheckpointMeta()), buf, Method.SPAR_HA, HOLD)
    hold = holdout_mask(build_batch(buf, net.cfg), HOLD.holdout_fraction)
    excluded = HitlBuffer(
        [
            [replace(s, excluded=bool(hold[i, t])) for t, s in enumerate(ep)]
            for i, ep in enumerate(buf.episodes)
        ]
    )
    _, plain = retrain(
        (net, CheckpointMeta()), excluded, Method.SPAR_HA, replace(HOLD, holdout_fraction=0.0)
    )
    assert plain.holdout_steps == 0 and plain.kept_epoch is None
    n = len(held.loss_per_epoch)
    assert 0 < n < len(plain.loss_per_epoch)
    assert held.loss_per_epoch == pytest.approx(plain.loss_per_epoch[:n], rel=1e-6)
