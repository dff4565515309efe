"""SPAR-Q, the product default: learn from every label (interventions and answered queries).

Notation. A step t of the buffer has the state s_t (z_t, the frozen GRU's output), the
proposal a^a_t, the overseer's action a^h_t (a^a_t where they approved) and the executed
a^e_t. ``mu(a)`` is the *motion* a raw action flies under the checkpoint's switches
(``core.actions.effective_action``: 8 motions under the default switches), and

    log P_theta(m | s) = logsumexp_{a : mu(a) = m} sum_b log pi_theta,b(a_b | s)

is the policy's probability of flying motion m: the joint log-probs of the 81 raw actions
marginalised over the actions that fly the same motion. The loss is

    L_Q = sum_{t in D_lab} w~_t [-log P_theta(mu(a^h_t) | s_t)]                  (motion BC)
        + c_p sum_{t in D_diff} w~'_t [-log sigma(log P_theta(mu(a^h_t)|s_t)
                                                   - log P_theta(mu(a^a_t)|s_t))]  (preference)
        + c_a mean_{t in S_app} [-log P_theta(mu(a^e_t) | s_t)]                    (anchor)

with D_lab the valid labelled steps (an intervention or an answered query), w_t their
``HitlBatch.label_weight`` (1 on an intervention, 1/p_t on a query asked with inclusion
probability p_t) and w~_t = w_t / sum_{D_lab} w; D_diff the labelled steps whose motion
differs from the proposal's, w~' the weights renormalised over D_diff; S_app a sample of
at most ``q_max_approvals`` valid unlabelled approved steps (all of them when fewer),
drawn by a generator seeded from the buffer's fingerprint (the same buffer gives the same
sample). c_p = ``q_pref_weight``, c_a = ``q_anchor_weight``.

Bounded cost: exactly ``epochs * steps_per_epoch`` full-minibatch Adam steps on the
policy head, over the minibatch D_lab + S_app, whose size is at most ``q_max_labels`` +
``q_max_approvals``. The labels are always kept up to ``q_max_labels`` (512: more than
three sorties' label budgets of 150, so a query run never drops one; an online buffer of
interventions beyond it is sampled uniformly, the weights kept), the approvals
subsampled. The GRU is
frozen, so z is computed once per retrain (one forward pass of the encoder, the only
part linear in the buffer); the incoming checkpoint is the warm start. So the gradient
work does not grow with the buffer.

Mirror images (``q_mirror``, on in the product default): the sums above also run over
the left-right mirror image of every step (the grid flipped, yaw and lateral choices
swapped, ``core.learn.mirror``), with the same weights; the minibatch caps double.

SPAR-H's reward head and FOCOPS are not part of SPAR-Q: with ``q_focops`` (an ablation
switch) a Bradley-Terry step on the reward head over D_pref and a FOCOPS term on the
approved steps are added at every gradient step, as in SPAR-H; the ablation on the
reserved seeds (bench/results/paper/product_sweep.json) decides whether they stay.
"""

from __future__ import annotations

import hashlib
from functools import cache

import torch
import torch.nn.functional as F
from torch import Tensor

from core.actions import ActionSwitches, action_to_index, all_actions, effective_action
from core.learn import losses as L
from core.learn.batch import HitlBatch
from core.learn.mirror import mirror_actions, mirror_obs, mirrored_batch
from core.learn.retrain_types import (
    EpochCallback,
    EpochReport,
    RetrainConfig,
    RetrainDivergedError,
    RetrainStats,
)
from core.model import RiverNet

N_JOINT = 81
MOTION_FLOOR = 1e-30  # P(m|s) below this (float32 underflow) is taken as this


@cache
def motion_table(switches: ActionSwitches) -> tuple[Tensor, Tensor, int]:
    """(81, 4) long: the raw actions in index order; (81,) long: the motion each flies;
    and the number of distinct motions (motions numbered in order of first appearance)."""
    motions: dict[int, int] = {}
    index = []
    for a in all_actions():
        key = action_to_index(effective_action(a, switches))
        index.append(motions.setdefault(key, len(motions)))
    actions = torch.tensor(all_actions(), dtype=torch.long)
    return actions, torch.tensor(index, dtype=torch.long), len(motions)


def motion_of(actions: Tensor, switches: ActionSwitches) -> Tensor:
    """(...) long: the motion index of each raw action (..., 4)."""
    _, motion, _ = motion_table(switches)
    flat = actions[..., 0] * 27 + actions[..., 1] * 9 + actions[..., 2] * 3 + actions[..., 3]
    return motion[flat]


def motion_log_probs(logits: Tensor, switches: ActionSwitches) -> Tensor:
    """log P(m | s) (..., M) from per-branch logits (..., 4, 3): the 81 joint
    probabilities (a product of the four branches) summed over the actions that fly the
    same motion, i.e. the log-sum-exp of their joint log-probs. Computed as one matmul
    with the (81, M) membership matrix; a motion whose probability underflows float32 is
    floored at ``MOTION_FLOOR`` rather than -inf."""
    _, motion, n = motion_table(switches)
    p = torch.softmax(logits, dim=-1)  # (..., 4, 3)
    joint = torch.einsum(
        "...i,...j,...k,...l->...ijkl", p[..., 0, :], p[..., 1, :], p[..., 2, :], p[..., 3, :]
    )
    member = F.one_hot(motion, n).to(p.dtype)  # (81, M)
    pm = joint.flatten(-4) @ member  # (..., M)
    return torch.log(pm.clamp(min=MOTION_FLOOR))


def spar_q_loss(
    mlogp: Tensor,
    m_h: Tensor,
    m_a: Tensor,
    m_e: Tensor,
    labelled: Tensor,
    weight: Tensor,
    approved: Tensor,
    pref_weight: float,
    anchor_weight: float,
) -> tuple[Tensor, dict[str, Tensor]]:
    """L_Q of the module docstring on flat (B,) tensors; ``mlogp`` is (B, M).

    ``labelled`` / ``approved`` are bool masks of D_lab and S_app, ``weight`` the labels'
    w_t (ignored off ``labelled``). Returns the loss and its three terms.
    """
    lp_h = mlogp.gather(-1, m_h.unsqueeze(-1)).squeeze(-1)
    lp_a = mlogp.gather(-1, m_a.unsqueeze(-1)).squeeze(-1)
    lp_e = mlogp.gather(-1, m_e.unsqueeze(-1)).squeeze(-1)
    w = torch.where(labelled, weight, torch.zeros_like(weight))
    bc = (-lp_h * w).sum() / w.sum().clamp(min=1e-12)
    diff = labelled & (m_h != m_a)
    wd = torch.where(diff, weight, torch.zeros_like(weight))
    pref = (-F.logsigmoid(lp_h - lp_a) * wd).sum() / wd.sum().clamp(min=1e-12)
    anchor = L.masked_mean(-lp_e, approved)
    total = bc + pref_weight * pref + anchor_weight * anchor
    return total, {"bc": bc, "pref": pref, "anchor": anchor}


def minibatch_index(
    b: HitlBatch, max_labels: int, max_approvals: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Flat indices into (N*T) of the minibatch: the valid labels (all of them up to
    ``max_labels``, else that many sampled), and at most ``max_approvals`` valid unlabelled
    approved steps; samples without replacement by a generator seeded from the buffer's
    fingerprint (the same buffer, the same minibatch). Returns (index, is_label, is_approval)."""
    valid = b.valid.reshape(-1)
    label = (b.intervened | b.demonstrated).reshape(-1) & valid
    approval = valid & ~label
    seed = int(hashlib.sha256(b.fingerprint.encode()).hexdigest()[:8], 16)
    gen = torch.Generator().manual_seed(seed)
    lab_idx = _sample(label.nonzero().squeeze(1), max_labels, gen)
    app_idx = _sample(approval.nonzero().squeeze(1), max_approvals, gen)
    index = torch.cat([lab_idx, app_idx])
    is_label = torch.zeros(len(index), dtype=torch.bool)
    is_label[: len(lab_idx)] = True
    return index, is_label, ~is_label


def _sample(idx: Tensor, n: int, gen: torch.Generator) -> Tensor:
    if len(idx) <= n:
        return idx
    return torch.sort(idx[torch.randperm(len(idx), generator=gen)[:n]]).values


def spar_q_inner(
    net: RiverNet,
    z: Tensor,
    ref_logits: Tensor,
    b: HitlBatch,
    cfg: RetrainConfig,
    stats: RetrainStats,
    on_epoch: EpochCallback | None = None,
) -> None:
    """``epochs * steps_per_epoch`` Adam steps of L_Q on the policy head over the minibatch
    (and, with ``q_focops``, SPAR-H's reward BT and FOCOPS terms on the full buffer);
    ``on_epoch`` hears each epoch's report (the worker's progress, the admin's loss curve)."""
    sw = net.cfg.switches
    max_labels, max_approvals = cfg.q_max_labels, cfg.q_max_approvals
    if cfg.q_mirror:
        # Every step again as its mirror image (``core.learn.mirror``): the frozen GRU
        # encodes the mirrored episodes once, like the originals; the caps double so that
        # the mirror adds to the minibatch rather than displacing originals.
        with torch.no_grad():
            z_m, _ = net.encode(mirror_obs(b.obs), mirror_actions(b.prev_actions))
            ref_logits = torch.cat([ref_logits, net.policy_logits(z_m)])
        z, b = torch.cat([z, z_m]), mirrored_batch(b)
        max_labels, max_approvals = 2 * max_labels, 2 * max_approvals
    index, is_label, is_approval = minibatch_index(b, max_labels, max_approvals)
    stats.minibatch_steps = len(index)
    flat = lambda x: x.reshape(-1, *x.shape[2:])[index]  # noqa: E731
    zb = flat(z)
    m_h, m_a, m_e = (motion_of(flat(a), sw) for a in (b.human, b.agent, b.executed))
    weight = flat(b.label_weight)
    # An intervention's weight is 1 even if a buffer recorded none (older stores).
    weight = torch.where(flat(b.intervened) & (weight <= 0), torch.ones_like(weight), weight)
    pi_opt = torch.optim.Adam(net.policy_head.parameters(), lr=cfg.lr, fused=True)
    focops_parts = _FocopsParts(net, z, ref_logits, b, cfg) if cfg.q_focops else None
    n_steps = cfg.epochs * cfg.steps_per_epoch
    for step in range(n_steps):
        if focops_parts is not None:
            focops_parts.reward_step()
        mlogp = motion_log_probs(net.policy_logits(zb), sw)
        loss, _ = spar_q_loss(
            mlogp,
            m_h,
            m_a,
            m_e,
            is_label,
            weight,
            is_approval,
            cfg.q_pref_weight,
            cfg.q_anchor_weight,
        )
        if focops_parts is not None:
            loss = loss + cfg.alpha * focops_parts.focops()
        if not torch.isfinite(loss):
            raise RetrainDivergedError(
                f"SPAR-Q loss is {float(loss.detach())} at step {step + 1}; lower lr"
            )
        pi_opt.zero_grad(set_to_none=True)
        loss.backward()
        pi_opt.step()
        stats.gradient_steps += 1
        if (step + 1) % cfg.steps_per_epoch == 0:
            stats.policy_loss_per_epoch.append(float(loss.detach()))
            stats.reward_loss_per_epoch.append(0.0)
            stats.loss_per_epoch.append(float(loss.detach()))
            if on_epoch is not None:
                with torch.no_grad():
                    kl = L.masked_mean(L.categorical_kl(net.policy_logits(z), ref_logits), b.valid)
                on_epoch(
                    EpochReport(
                        epoch=(step + 1) // cfg.steps_per_epoch,
                        epochs=cfg.epochs,
                        loss=stats.loss_per_epoch[-1],
                        policy_loss=stats.policy_loss_per_epoch[-1],
                        reward_loss=0.0,
                        kl=float(kl),
                        gate_acceptance=None,
                    )
                )


class _FocopsParts:
    """SPAR-H's reward head (BT on D_pref) and FOCOPS (on approved steps): the ablation."""

    def __init__(
        self, net: RiverNet, z: Tensor, ref_logits: Tensor, b: HitlBatch, cfg: RetrainConfig
    ) -> None:
        self.net, self.z, self.ref_logits, self.b, self.cfg = net, z, ref_logits, b, cfg
        self.r_opt = torch.optim.Adam(net.reward_head.parameters(), lr=cfg.lr, fused=True)
        self.r_in = {k: net.reward_input(z, getattr(b, k)) for k in ("human", "agent", "executed")}
        self.mask = b.valid & ~b.intervened
        self.ref_logp_e = RiverNet.log_prob(ref_logits, b.executed)

    def reward_step(self) -> None:
        if self.b.n_preferences == 0:
            return
        r = self.net.reward_of
        loss = L.spar_r_loss(r(self.r_in["human"]), r(self.r_in["agent"]), self.b.pref)
        self.r_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.r_opt.step()

    def focops(self) -> Tensor:
        cfg, b = self.cfg, self.b
        logits = self.net.policy_logits(self.z)
        with torch.no_grad():
            G = L.reward_to_go(self.net.reward_of(self.r_in["executed"]), b.valid, cfg.gamma, cfg.k)
            A = L.standardise_per_episode(G, self.mask, cfg.eps)
        kl = L.categorical_kl(logits, self.ref_logits)
        logp_e = RiverNet.log_prob(logits, b.executed)
        return L.focops_loss(logp_e, self.ref_logp_e, kl, A, self.mask, cfg.eta, cfg.lam)


def np_motion_of(action: tuple[int, int, int, int], switches: ActionSwitches) -> int:
    """The motion index of one raw action (numpy-free helper for reports and tests)."""
    _, motion, _ = motion_table(switches)
    return int(motion[action_to_index(action)])


__all__ = [
    "minibatch_index",
    "motion_log_probs",
    "motion_of",
    "motion_table",
    "np_motion_of",
    "spar_q_inner",
    "spar_q_loss",
]
