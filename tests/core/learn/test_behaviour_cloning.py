"""Behaviour cloning of the overseer: labels on every step, GRU frozen or not."""

from __future__ import annotations

import pytest
import torch

from core.buffer import BufferError
from core.learn import build_batch
from core.learn.behaviour_cloning import clone_overseer, labelled_buffer
from core.model import RiverNet, RiverNetConfig

from .buffers import make_buffer

LABEL = (0, 1, 0, 1)  # up + forward: a label no random policy picks by chance every time


def _net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig(latent_dim=32, policy_hidden=32, reward_hidden=32))


def _labels(buf):
    return [[LABEL] * len(ep) for ep in buf.episodes]


def test_labelled_buffer_keeps_what_was_flown():
    buf = make_buffer()
    lab = labelled_buffer(buf, _labels(buf))
    for a, b in zip(buf.steps(), lab.steps(), strict=True):
        assert b.human_action == LABEL and b.intervened and b.relabelled
        assert b.executed_action == a.executed_action and b.agent_action == a.agent_action
    with pytest.raises(BufferError, match="one label per step"):
        labelled_buffer(buf, _labels(buf)[:-1])


@pytest.mark.parametrize("freeze", [True, False])
def test_cloning_makes_the_label_likely_and_freezes_only_when_asked(freeze):
    net, buf = _net(), make_buffer()
    labels = _labels(buf)
    clone, loss = clone_overseer(net, buf, labels, steps=60, lr=1e-2, freeze_encoder=freeze)
    b = build_batch(labelled_buffer(buf, labels), net.cfg)

    def nll(n: RiverNet) -> float:
        with torch.no_grad():
            z, _ = n.encode(b.obs, b.prev_actions)
            return float(-(n.log_prob(n.policy_logits(z), b.human) * b.valid).sum() / b.valid.sum())

    assert nll(clone) < 0.5 * nll(net) and loss == pytest.approx(nll(clone), rel=0.2)
    same_gru = all(
        torch.equal(p, q)
        for p, q in zip(net.encoder.parameters(), clone.encoder.parameters(), strict=True)
    )
    assert same_gru == freeze
    with pytest.raises(ValueError, match="steps"):
        clone_overseer(net, buf, labels, steps=0, lr=1e-2)


def test_a_label_budget_fits_only_that_many_drawn_steps():
    from core.learn.behaviour_cloning import _draw

    net, buf = _net(), make_buffer()
    b = build_batch(labelled_buffer(buf, _labels(buf)), net.cfg)
    drawn = _draw(b.valid, 3, torch.Generator().manual_seed(1))
    assert int(drawn.sum()) == 3 and not bool((drawn & ~b.valid).any())  # valid steps only
    again = _draw(b.valid, 3, torch.Generator().manual_seed(1))
    assert torch.equal(drawn, again)  # seeded
    assert torch.equal(_draw(b.valid, 10_000, None), b.valid)  # a budget above the steps: all
    # The steps outside the draw carry different labels: only the drawn ones are learnt.
    other = (2, 1, 2, 1)
    n_valid = int(b.valid.sum())
    flat = iter(drawn[b.valid].tolist())
    labels = [[LABEL if next(flat) else other for _ in ep] for ep in buf.episodes]
    assert sum(sum(a == LABEL for a in ep) for ep in labels) == 3 < n_valid
    gen = torch.Generator().manual_seed(1)
    clone, _ = clone_overseer(net, buf, labels, steps=80, lr=1e-2, label_budget=3, generator=gen)
    bl = build_batch(labelled_buffer(buf, labels), net.cfg)
    with torch.no_grad():
        z, _ = clone.encode(bl.obs, bl.prev_actions)
        logp = clone.log_prob(clone.policy_logits(z), bl.human)
    assert float(logp[drawn].mean()) > float(logp[bl.valid & ~drawn].mean())
    with pytest.raises(ValueError, match="label_budget"):
        clone_overseer(net, buf, labels, steps=1, lr=1e-2, label_budget=0)
