"""The product default (SPAR-Q; SPAR-HA beside it): importable, taken by retrain(), honest."""

from __future__ import annotations

import torch

from core.learn import (
    Method,
    RetrainConfig,
    build_batch,
    product_default,
    product_default_record,
    retrain,
)
from core.learn import losses as L
from core.learn.holdout import holdout_mask
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import CheckpointMeta

from .buffers import make_buffer


def _net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig(latent_dim=32, policy_hidden=32, reward_hidden=32))


def test_product_default_is_spar_q_and_retrain_takes_it() -> None:
    method, cfg = product_default()
    assert method is Method.SPAR_Q and isinstance(cfg, RetrainConfig)
    record = product_default_record()
    assert record["method"] == "SPAR-Q" and record["retrain"] == cfg.to_dict()
    assert record["query_rule"] in ("Q1", "Q2", "Q3") and record["label_budget"] == 150
    (_, meta), stats = retrain((_net(), CheckpointMeta()), make_buffer(), "SPAR-Q", cfg)
    assert meta.method == "SPAR-Q" and stats.noop_reason is None
    assert stats.gradient_steps == cfg.epochs * cfg.steps_per_epoch
    assert meta.hyperparams["steps_per_epoch"] == cfg.steps_per_epoch


def test_holdout_mask_takes_every_fifth_intervention() -> None:
    bt = build_batch(make_buffer(), RiverNetConfig())
    n = int((bt.intervened & bt.valid).sum())
    mask = holdout_mask(bt, 0.2)
    assert int(mask.sum()) == n // 5
    assert bool((mask <= (bt.intervened & bt.valid)).all())
    assert not holdout_mask(bt, 0.0).any()


def test_held_out_steps_leave_the_losses_and_the_kept_epoch_is_the_best() -> None:
    net = _net()
    buf = make_buffer()
    cfg = RetrainConfig(lr=3e-2, epochs=12, steps_per_epoch=3, patience=2)
    (new, _), stats = retrain((net, CheckpointMeta()), buf, Method.SPAR_HA, cfg)
    bt = build_batch(buf, net.cfg)
    hold = holdout_mask(bt, cfg.holdout_fraction)
    assert stats.holdout_steps == int(hold.sum()) > 0
    with torch.no_grad():
        z, _ = new.encode(bt.obs, bt.prev_actions)
        nll = float(L.masked_mean(-new.log_prob(new.policy_logits(z), bt.human), hold))
    # The returned heads are the kept epoch's: their held-out score is the recorded one,
    # and no worse than the incoming weights'.
    assert stats.holdout_nll_kept is not None and stats.holdout_nll_before is not None
    assert abs(nll - stats.holdout_nll_kept) < 1e-5
    assert stats.holdout_nll_kept <= stats.holdout_nll_before
    assert stats.kept_epoch is not None and stats.kept_epoch <= len(stats.loss_per_epoch)


def test_spar_ha_is_a_noop_without_interventions() -> None:
    buf = make_buffer()
    clean = type(buf)(
        [
            [
                type(s)(
                    obs=s.obs,
                    agent_action=s.agent_action,
                    human_action=None,
                    executed_action=s.agent_action,
                    intervened=False,
                )
                for s in ep
            ]
            for ep in buf.episodes
        ]
    )
    _, stats = retrain((_net(), CheckpointMeta()), clean, Method.SPAR_HA)
    assert stats.noop_reason is not None and "no intervened step" in stats.noop_reason


def test_anchor_is_iwr_weighted_nll_of_the_executed_action() -> None:
    logp = torch.tensor([[-1.0, -2.0, -3.0]])
    inter = torch.tensor([[True, False, False]])
    valid = torch.ones(1, 3, dtype=torch.bool)
    # weights: 2 approved / 1 intervened -> 2 on the intervened step, 1 elsewhere
    assert abs(float(L.iwr_loss(logp, inter, valid)) - (2 * 1 + 2 + 3) / 3) < 1e-6
