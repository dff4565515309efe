"""SPAR-Q, the product default: the motion marginal, the weighted loss, the bounded cost."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from core.actions import ActionSwitches, all_actions, effective_action
from core.buffer import HitlBuffer
from core.learn import Method, RetrainConfig, build_batch, retrain
from core.learn.retrain_types import RetrainConfigError
from core.learn.spar_q import minibatch_index, motion_log_probs, motion_of, spar_q_loss
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import CheckpointMeta

from .buffers import make_buffer

SWITCHES = [
    ActionSwitches(),
    ActionSwitches(block_backward=False, first_branch_wins=True),
    ActionSwitches(block_backward=True, first_branch_wins=False),
]


def _net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig(latent_dim=32, policy_hidden=32, reward_hidden=32))


@pytest.mark.parametrize("switches", SWITCHES)
def test_motion_marginal_equals_brute_force(switches: ActionSwitches) -> None:
    torch.manual_seed(1)
    logits = torch.randn(3, 4, 3) * 2
    got = motion_log_probs(logits, switches).exp()  # (3, M)
    logp = torch.log_softmax(logits, -1)
    for row in range(3):
        want: dict[tuple[int, ...], float] = {}
        for a in all_actions():
            joint = float(torch.stack([logp[row, b, a[b]] for b in range(4)]).sum().exp())
            key = effective_action(a, switches)
            want[key] = want.get(key, 0.0) + joint
        # Each raw action's motion index points at the brute-force sum of its motion.
        for a in all_actions():
            m = int(motion_of(torch.tensor(a), switches))
            assert float(got[row, m]) == pytest.approx(want[effective_action(a, switches)], 1e-5)
        assert float(got[row].sum()) == pytest.approx(1.0, 1e-5)
    assert got.shape[1] == len(set(effective_action(a, switches) for a in all_actions()))


def test_actions_flying_the_same_motion_score_the_same() -> None:
    sw = ActionSwitches()
    # Under first_branch_wins, up + yaw left flies "up": the same motion as plain up.
    assert int(motion_of(torch.tensor((0, 0, 1, 1)), sw)) == int(
        motion_of(torch.tensor((0, 1, 1, 1)), sw)
    )
    assert int(motion_of(torch.tensor((1, 0, 1, 1)), sw)) != int(
        motion_of(torch.tensor((0, 1, 1, 1)), sw)
    )


def _flat_inputs(n: int = 6) -> dict[str, torch.Tensor]:
    torch.manual_seed(2)
    return {
        "m_h": torch.tensor([0, 1, 2, 3, 4, 5])[:n],
        "m_a": torch.tensor([0, 2, 2, 1, 4, 0])[:n],
        "m_e": torch.tensor([0, 1, 2, 3, 4, 5])[:n],
        "labelled": torch.tensor([True, True, True, False, False, False])[:n],
        "approved": torch.tensor([False, False, False, True, True, True])[:n],
    }


def test_a_labels_weight_changes_the_gradient() -> None:
    x = _flat_inputs()
    logits = torch.randn(6, 8)

    def grad(weight: torch.Tensor) -> torch.Tensor:
        lg = logits.clone().requires_grad_(True)
        loss, _ = spar_q_loss(
            torch.log_softmax(lg, -1), weight=weight, pref_weight=1.0, anchor_weight=0.1, **x
        )
        loss.backward()
        assert lg.grad is not None
        return lg.grad

    ones = torch.ones(6)
    heavy = ones.clone()
    heavy[1] = 10.0
    g1, g2 = grad(ones), grad(heavy)
    assert not torch.allclose(g1[1], g2[1])
    # Scaling every weight alike changes nothing: the weights are normalised.
    assert torch.allclose(grad(ones * 7.0), g1, atol=1e-6)
    # Weights off the labelled steps are ignored.
    off = ones.clone()
    off[4] = 50.0
    assert torch.allclose(grad(off), g1, atol=1e-6)


def test_the_loss_counts_demonstrations() -> None:
    x = _flat_inputs()
    mlogp = torch.log_softmax(torch.randn(6, 8), -1)
    w = torch.ones(6)
    base, _ = spar_q_loss(mlogp, weight=w, pref_weight=1.0, anchor_weight=0.1, **x)
    more = dict(x, labelled=x["labelled"].clone(), approved=x["approved"].clone())
    more["labelled"][3], more["approved"][3] = True, False  # step 3 answered a query
    with_q, terms = spar_q_loss(mlogp, weight=w, pref_weight=1.0, anchor_weight=0.1, **more)
    assert float(with_q) != pytest.approx(float(base))
    want_bc = float(-(mlogp[[0, 1, 2, 3], x["m_h"][:4]]).mean())
    assert float(terms["bc"]) == pytest.approx(want_bc, 1e-6)


def _queried_buffer(seed: int = 0, p: float = 0.1) -> HitlBuffer:
    """make_buffer with every 4th approved step an answered query (inclusion prob p)."""
    out = HitlBuffer()
    rng = np.random.default_rng(seed)
    k = 0
    for ep in make_buffer(seed=seed).episodes:
        steps = []
        for s in ep:
            if not s.intervened and k % 4 == 0:
                v = [int(x) for x in rng.integers(0, 2, 4)]
                h = (v[0], v[1], v[2], v[3])
                s = replace(
                    s, human_action=h, executed_action=h, demonstrated=True, query_probability=p
                )
            steps.append(s)
            k += 1
        out.append_episode(steps)
    return out


def test_retrain_learns_from_queries_and_reports_them() -> None:
    buf = _queried_buffer()
    assert buf.n_demonstrations > 0
    cfg = RetrainConfig(epochs=1, steps_per_epoch=20, lr=1e-2)
    (new, meta), stats = retrain((_net(), CheckpointMeta()), buf, Method.SPAR_Q, cfg)
    assert stats.noop_reason is None and stats.n_demonstrations == buf.n_demonstrations
    assert meta.data["n_demonstrations"] == buf.n_demonstrations
    b = build_batch(buf, new.cfg)
    with torch.no_grad():
        z, _ = new.encode(b.obs, b.prev_actions)
        z0, _ = _net().encode(b.obs, b.prev_actions)
        sw = new.cfg.switches
        lab = b.demonstrated
        m_h = motion_of(b.human, sw)
        before = motion_log_probs(_net().policy_logits(z0), sw).gather(-1, m_h[..., None])[..., 0]
        after = motion_log_probs(new.policy_logits(z), sw).gather(-1, m_h[..., None])[..., 0]
    assert float(after[lab].mean()) > float(before[lab].mean())  # the answers got likelier
    # Without any label SPAR-Q has nothing to learn: a documented no-op.
    _, none = retrain(
        (_net(), CheckpointMeta()), make_buffer(intervene_every=None), Method.SPAR_Q, cfg
    )
    assert none.noop_reason is not None and none.gradient_steps == 0


def test_cost_bound_steps_do_not_grow_with_the_buffer() -> None:
    cfg = RetrainConfig(epochs=2, steps_per_epoch=3, q_max_labels=6, q_max_approvals=5)
    small = make_buffer(lengths=(6, 5))
    big = HitlBuffer()
    for seed in range(6):
        for ep in make_buffer(lengths=(9, 8, 7), seed=seed).episodes:
            big.append_episode(ep)
    _, s_small = retrain((_net(), CheckpointMeta()), small, Method.SPAR_Q, cfg)
    _, s_big = retrain((_net(), CheckpointMeta()), big, Method.SPAR_Q, cfg)
    assert s_small.gradient_steps == s_big.gradient_steps == 6
    assert s_big.n_steps > 10 * s_small.n_steps
    assert s_big.minibatch_steps == 6 + 5  # capped: labels and approvals sampled
    assert s_small.minibatch_steps == s_small.n_interventions + 5  # its labels all kept


def test_minibatch_keeps_every_label_and_is_deterministic() -> None:
    b = build_batch(_queried_buffer(), RiverNetConfig())
    idx, is_label, is_app = minibatch_index(b, max_labels=1000, max_approvals=3)
    assert int(is_label.sum()) == b.n_labels and int(is_app.sum()) == 3
    again, _, _ = minibatch_index(b, max_labels=1000, max_approvals=3)
    assert torch.equal(idx, again)
    flat_label = (b.intervened | b.demonstrated).reshape(-1)
    assert bool(flat_label[idx[is_label]].all()) and not bool(flat_label[idx[is_app]].any())


def test_focops_ablation_switch_runs_and_moves_the_reward_head() -> None:
    net = _net()
    cfg = RetrainConfig(epochs=1, steps_per_epoch=5, lr=1e-2, q_focops=True)
    (new, _), _ = retrain((net, CheckpointMeta()), make_buffer(), Method.SPAR_Q, cfg)
    moved = any(
        not torch.equal(p, q)
        for p, q in zip(net.reward_head.parameters(), new.reward_head.parameters(), strict=True)
    )
    assert moved
    (off, _), _ = retrain(
        (net, CheckpointMeta()), make_buffer(), Method.SPAR_Q, replace(cfg, q_focops=False)
    )
    assert all(
        torch.equal(p, q)
        for p, q in zip(net.reward_head.parameters(), off.reward_head.parameters(), strict=True)
    )


def test_bad_spar_q_settings_are_refused() -> None:
    with pytest.raises(RetrainConfigError, match="q_max_approvals"):
        RetrainConfig(q_max_approvals=0)
    with pytest.raises(RetrainConfigError, match="q_anchor_weight"):
        RetrainConfig(q_anchor_weight=-1.0)
