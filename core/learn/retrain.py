"""Algorithm 1's inner loop: E epochs over the cumulative buffer, GRU frozen.

One ``retrain`` call is what happens at an episode boundary: the reference policy
pi_theta0 is the snapshot of the incoming checkpoint (the policy at the end of the
previous episode), z is computed once with the frozen GRU (it cannot change while the
encoder is frozen, which makes E epochs cheap), and each epoch does full-batch steps:

1. reward BT on D_pref (Eq. spar-r), reward head only                 [SPAR-H, SPAR-R]
2. r_t = R_phi(s_t, a^e_t), K-step reward-to-go, standardised per episode (Eq. rtg).
   Every valid step's reward enters its predecessors' K-step sums (intervened steps are
   part of the executed trajectory); the advantages are standardised over, and used on,
   the m_t = 0 steps only ("D minus D_pref" of Algorithm 1, "m_t = 0" of Eq. spar-h).
3. KL_t and rho_t against pi_theta0; FOCOPS on m_t = 0 steps (Eqs. ratio, focops_loss)
4. the method's policy loss, policy head only: SPAR-H = SPAR-P + alpha FOCOPS,
   SPAR-R = FOCOPS, SPAR-P, SPAR-D (reference refreshed by snapshot at each epoch, as
   the paper says), IWR, HG-DAgger, COACH; and the product default SPAR-HA = anchor +
   SPAR-P + alpha FOCOPS (``losses.spar_ha_loss``). The product default SPAR-Q has its
   own bounded loop over a minibatch of labels and sampled approvals (``core.learn.spar_q``).

SPAR-HA alone holds out a split of the buffer's intervened steps (every
1/``holdout_fraction``-th, in buffer order) from all its losses, scores -log pi(a^h|s) on
them after every epoch, and returns the heads of the best epoch (epoch 0 = the incoming
weights), stopping after ``patience`` epochs without improvement. The paper's seven
methods ignore these settings.

Nothing to learn is a documented no-op, reported in ``RetrainStats.noop_reason``:
SPAR-P / SPAR-D with an empty D_pref, IWR / HG-DAgger with no intervened step. SPAR-H
and SPAR-R with an empty D_pref skip their BT terms (``skipped_terms``) and still run
FOCOPS under the unchanged R_phi, as Algorithm 1 would.

The hyperparameters, stats and per-epoch reports are ``core.learn.retrain_types``;
SPAR-HA's held-out split and early stopping are ``core.learn.holdout``.

Threads: the tensors are tiny; run retraining with ``torch.set_num_threads(1)`` (see
bench/retrain.py: a second intra-op thread only slows it down on shared cores).
"""

from __future__ import annotations

import copy
import time
from dataclasses import replace
from pathlib import Path

import torch
from torch import Tensor

from core.buffer import HitlBuffer
from core.learn import losses as L
from core.learn.batch import HitlBatch, build_batch
from core.learn.holdout import EarlyStop, holdout_mask
from core.learn.methods import Method
from core.learn.retrain_types import (
    EpochCallback,
    EpochReport,
    RetrainConfig,
    RetrainDivergedError,
    RetrainStats,
)
from core.learn.spar_q import spar_q_inner
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, CheckpointMeta, load_checkpoint

CheckpointLike = Checkpoint | tuple[RiverNet, CheckpointMeta] | str | Path


def retrain(
    checkpoint: CheckpointLike,
    buffer: HitlBuffer | HitlBatch,
    method: Method | str,
    config: RetrainConfig | None = None,
    *,
    on_epoch: EpochCallback | None = None,
) -> tuple[Checkpoint, RetrainStats]:
    """Retrain a copy of ``checkpoint`` on the cumulative ``buffer`` with ``method``.

    The input net is never modified. ``on_epoch`` (optional) hears an ``EpochReport``
    after every epoch; an exception it raises propagates and no weights are returned.
    Returns the new checkpoint (meta: method, hyperparameters, parent sha256, data counts
    and fingerprint; unsaved, so its ``sha256`` is None) and the stats. Raises
    ``EmptyBufferError`` for a buffer with no usable step, ``UnknownMethodError`` for a
    bad method name.
    """
    t0 = time.perf_counter()
    cfg = config or RetrainConfig()
    m = Method.parse(method)
    parent_net, parent_meta = _resolve(checkpoint)
    net = copy.deepcopy(parent_net)
    batch = buffer if isinstance(buffer, HitlBatch) else build_batch(buffer, net.cfg)
    stats = RetrainStats(
        method=m.value,
        n_episodes=batch.n_episodes,
        n_steps=batch.n_steps,
        n_interventions=batch.n_interventions,
        n_preferences=batch.n_preferences,
        n_demonstrations=batch.n_demonstrations,
    )

    for p in net.encoder.parameters():
        p.requires_grad_(False)  # frozen GRU: its hidden state stays valid across the swap
    with torch.no_grad():
        z, _ = net.encode(batch.obs, batch.prev_actions)  # (N, T, 64), fixed for the retrain
        ref_logits = net.policy_logits(z)  # pi_theta0, (N, T, 4, 3)
    stats.reward_pref_acc_before, stats.policy_pref_acc_before = _pref_accuracy(net, z, batch)

    stats.noop_reason = _noop_reason(m, batch)
    if stats.noop_reason is None and m is Method.SPAR_Q:
        spar_q_inner(net, z, ref_logits, batch, cfg, stats, on_epoch)
    elif stats.noop_reason is None:
        _inner_loop(net, z, ref_logits, batch, m, cfg, stats, on_epoch)

    with torch.no_grad():
        kl = L.categorical_kl(net.policy_logits(z), ref_logits)
        stats.kl = float(L.masked_mean(kl, batch.valid))
    stats.reward_pref_acc_after, stats.policy_pref_acc_after = _pref_accuracy(net, z, batch)
    for p in net.encoder.parameters():
        p.requires_grad_(True)
    stats.seconds = time.perf_counter() - t0
    meta = CheckpointMeta(
        method=m.value,
        hyperparams=cfg.to_dict(),
        parent_sha256=parent_meta.sha256,
        data={
            "n_episodes": batch.n_episodes,
            "n_steps": batch.n_steps,
            "n_interventions": batch.n_interventions,
            "n_preferences": batch.n_preferences,
            "fingerprint": batch.fingerprint,
            # Only when there are any: checkpoints of query-free buffers stay as they were.
            **({"n_demonstrations": batch.n_demonstrations} if batch.n_demonstrations else {}),
        },
        metrics={
            k: v
            for k, v in stats.to_dict().items()
            if k not in ("loss_per_epoch", "policy_loss_per_epoch", "reward_loss_per_epoch")
        },
    )
    return Checkpoint(net, meta), stats


def _resolve(checkpoint: CheckpointLike) -> tuple[RiverNet, CheckpointMeta]:
    if isinstance(checkpoint, str | Path):
        return load_checkpoint(checkpoint)
    net, meta = checkpoint
    if not isinstance(net, RiverNet) or not isinstance(meta, CheckpointMeta):
        raise TypeError("checkpoint must be a path or a (RiverNet, CheckpointMeta) pair")
    return net, meta


def _noop_reason(m: Method, b: HitlBatch) -> str | None:
    focops_steps = int((b.valid & ~b.intervened).sum())
    if m.needs_preferences and b.n_preferences == 0:
        return f"{m.value}: no preference pair (Eq. pref_dataset) among {b.n_steps} steps"
    if m.needs_interventions and b.n_interventions == 0:
        return f"{m.value}: no intervened step among {b.n_steps} steps"
    if m.needs_labels and b.n_labels == 0:
        return f"{m.value}: no labelled step (intervention or answered query) among {b.n_steps}"
    if m.uses_focops and b.n_preferences == 0 and focops_steps == 0:
        return f"{m.value}: neither a preference pair nor an approved (m=0) step"
    return None


def _inner_loop(
    net: RiverNet,
    z: Tensor,
    ref_logits: Tensor,
    b: HitlBatch,
    m: Method,
    cfg: RetrainConfig,
    stats: RetrainStats,
    on_epoch: EpochCallback | None = None,
) -> None:
    # One optimiser per head: each loss can only ever move its own head. Fused: the heads
    # are a few small tensors, so the per-tensor Python loop of the default Adam costs
    # more than the arithmetic (bench/loop.py's profile: ~0.6 ms per step per optimiser).
    pi_opt = torch.optim.Adam(net.policy_head.parameters(), lr=cfg.lr, fused=True)
    r_opt = torch.optim.Adam(net.reward_head.parameters(), lr=cfg.lr, fused=True)
    holdout = holdout_mask(b, cfg.holdout_fraction) if m is Method.SPAR_HA else None
    stopper: EarlyStop | None = None
    if holdout is not None and bool(holdout.any()):
        # The held-out steps leave every loss; the GRU still reads them (z is fixed).
        b = replace(b, valid=b.valid & ~holdout, pref=b.pref & ~holdout)
        stopper = EarlyStop(net, z, b.human, holdout, cfg.patience, stats)
    has_pref = b.n_preferences > 0
    focops_mask = b.valid & ~b.intervened  # Eq. spar-h: FOCOPS applies on m_t = 0
    run_bt = m.learns_reward and has_pref
    run_focops = m.uses_focops and bool(focops_mask.any())
    if m.learns_reward and not has_pref:
        stats.skipped_terms.append("SPAR-R reward BT: empty D_pref")
    if m is Method.SPAR_H and not has_pref:
        stats.skipped_terms.append("SPAR-P: empty D_pref")
    if m.uses_focops and not run_focops:
        stats.skipped_terms.append("FOCOPS: no approved (m=0) step")
    ref_logp_e = RiverNet.log_prob(ref_logits, b.executed)  # (N, T)
    # z and the recorded actions are fixed for the whole retrain: the reward head's inputs
    # are built once here, not at every gradient step.
    r_in_h, r_in_a, r_in_e = (net.reward_input(z, a) for a in (b.human, b.agent, b.executed))
    takeover = b.intervened & b.valid
    f = L.coach_feedback(b.intervened, cfg.zeta)
    if cfg.coach_use_labels:
        f = torch.where(b.label != 0, b.label, f)
    gates: list[float] = []

    for epoch in range(cfg.epochs):
        if m is Method.SPAR_D:  # the paper: "refresh pi_ref by snapshot at each epoch"
            with torch.no_grad():
                dpo_ref = net.policy_logits(z)
            dpo_ref_h, dpo_ref_a = net.log_prob(dpo_ref, b.human), net.log_prob(dpo_ref, b.agent)
        epoch_pi = epoch_r = 0.0
        epoch_gates = len(gates)
        for _ in range(cfg.steps_per_epoch):
            if run_bt:
                r_loss = L.spar_r_loss(net.reward_of(r_in_h), net.reward_of(r_in_a), b.pref)
                _check_finite(r_loss, "SPAR-R reward BT", epoch)
                r_opt.zero_grad(set_to_none=True)
                r_loss.backward()
                r_opt.step()
                epoch_r += float(r_loss.detach()) / cfg.steps_per_epoch

            logits = net.policy_logits(z)  # (N, T, 4, 3)
            # One log_softmax per step, shared by every action scored under these logits.
            branch_logp = torch.log_softmax(logits, dim=-1)
            logp_h = RiverNet.joint_log_prob(branch_logp, b.human)
            logp_a = RiverNet.joint_log_prob(branch_logp, b.agent)
            logp_e = RiverNet.joint_log_prob(branch_logp, b.executed)
            if run_focops:
                with torch.no_grad():  # advantages under the current R_phi, a constant here
                    r_hat = net.reward_of(r_in_e)  # (N, T)
                    G = L.reward_to_go(r_hat, b.valid, cfg.gamma, cfg.k)
                    A = L.standardise_per_episode(G, focops_mask, cfg.eps)
                kl = L.categorical_kl(logits, ref_logits)
                focops = L.focops_loss(
                    logp_e, ref_logp_e, kl, A, focops_mask, cfg.eta, cfg.lam, cfg.batch_mean_gate
                )
                gate = L.focops_gate(kl, focops_mask, cfg.eta, cfg.batch_mean_gate)
                gates.append(float(gate.sum() / focops_mask.sum()))
            else:
                focops = logits.sum() * 0.0

            if m in (Method.SPAR_H, Method.SPAR_P, Method.SPAR_HA):
                spar_p = L.spar_p_loss(logp_h, logp_a, b.pref)
            if m is Method.SPAR_H:
                pi_loss = L.spar_h_loss(spar_p, focops, cfg.alpha)
            elif m is Method.SPAR_R:
                pi_loss = focops
            elif m is Method.SPAR_P:
                pi_loss = spar_p
            elif m is Method.SPAR_D:
                pi_loss = L.spar_d_loss(
                    logp_h,
                    logp_a,
                    dpo_ref_h,
                    dpo_ref_a,
                    b.pref,
                    cfg.beta,
                )
            elif m is Method.IWR:
                pi_loss = L.iwr_loss(logp_e, b.intervened, b.valid)
            elif m is Method.HG_DAGGER:
                pi_loss = L.hg_dagger_loss(logp_h, takeover)
            elif m is Method.SPAR_HA:
                anchor = L.iwr_loss(logp_e, b.intervened, b.valid)  # the anchor is IWR's loss
                pi_loss = L.spar_ha_loss(anchor, spar_p, focops, cfg.alpha)
            else:
                pi_loss = L.coach_loss(logp_a, f, b.valid)

            _check_finite(pi_loss, f"{m.value} policy loss", epoch)
            if pi_loss.requires_grad:
                pi_opt.zero_grad(set_to_none=True)
                pi_loss.backward()
                pi_opt.step()
            epoch_pi += float(pi_loss.detach()) / cfg.steps_per_epoch
        stats.policy_loss_per_epoch.append(epoch_pi)
        stats.reward_loss_per_epoch.append(epoch_r)
        stats.loss_per_epoch.append(epoch_pi + epoch_r)
        if on_epoch is not None:
            on_epoch(_epoch_report(net, z, ref_logits, b, epoch, cfg, stats, gates[epoch_gates:]))
        if stopper is not None and stopper.after_epoch(epoch + 1):
            break
    if stopper is not None:
        stopper.restore_best()
    stats.gate_acceptance = sum(gates) / len(gates) if gates else None


@torch.no_grad()
def _epoch_report(
    net: RiverNet,
    z: Tensor,
    ref_logits: Tensor,
    b: HitlBatch,
    epoch: int,
    cfg: RetrainConfig,
    stats: RetrainStats,
    epoch_gates: list[float],
) -> EpochReport:
    kl = L.masked_mean(L.categorical_kl(net.policy_logits(z), ref_logits), b.valid)
    return EpochReport(
        epoch=epoch + 1,
        epochs=cfg.epochs,
        loss=stats.loss_per_epoch[-1],
        policy_loss=stats.policy_loss_per_epoch[-1],
        reward_loss=stats.reward_loss_per_epoch[-1],
        kl=float(kl),
        gate_acceptance=sum(epoch_gates) / len(epoch_gates) if epoch_gates else None,
    )


def _check_finite(loss: Tensor, what: str, epoch: int) -> None:
    if not torch.isfinite(loss):
        raise RetrainDivergedError(
            f"{what} is {float(loss.detach())} at epoch {epoch + 1}; lower lr or check the data"
        )


@torch.no_grad()
def _pref_accuracy(net: RiverNet, z: Tensor, b: HitlBatch) -> tuple[float | None, float | None]:
    if b.n_preferences == 0:
        return None, None
    r_ok = net.reward(z, b.human) > net.reward(z, b.agent)
    logits = net.policy_logits(z)
    p_ok = net.log_prob(logits, b.human) > net.log_prob(logits, b.agent)
    n = float(b.n_preferences)
    return float((r_ok & b.pref).sum()) / n, float((p_ok & b.pref).sum()) / n
