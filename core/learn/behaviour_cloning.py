"""Behaviour cloning of the overseer: the ceiling a learner could reach from the same data.

Every decided step of the HITL rollouts gets the overseer's own best action as its target
(``ScriptedOverseer(record_labels=True)``), not only the intervened ones; the policy head
(and, as an ablation, the GRU encoder too) is fitted by full-batch Adam on
-mean_t log pi(label_t | s_t). Unlike ``retrain`` this sees a label on every step, so it
measures how much of the overseer's skill the network can hold given these states.
With the encoder unfrozen the GRU's hidden states change, so such a net is not a
hot-swappable retrain of its parent; it is a measurement, never a product checkpoint.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import replace

import torch

from core.actions import Action
from core.buffer import BufferError, HitlBuffer
from core.learn.batch import build_batch
from core.learn.losses import masked_mean
from core.model import RiverNet


def labelled_buffer(buffer: HitlBuffer, labels: Sequence[Sequence[Action]]) -> HitlBuffer:
    """``buffer`` with a^h = the overseer's label and m = 1 on every step (a^e kept).

    The steps are marked ``relabelled`` (as an annotator's revision would be), so a^e
    stays what was flown and the GRU input is unchanged.
    """
    if len(labels) != len(buffer.episodes) or any(
        len(lab) != len(ep) for lab, ep in zip(labels, buffer.episodes, strict=False)
    ):
        raise BufferError("need one label per step of every episode")
    return HitlBuffer(
        [
            [
                replace(s, human_action=a, intervened=True, relabelled=True)
                for s, a in zip(ep, lab, strict=True)
            ]
            for ep, lab in zip(buffer.episodes, labels, strict=True)
        ]
    )


def clone_overseer(
    net: RiverNet,
    buffer: HitlBuffer,
    labels: Sequence[Sequence[Action]],
    *,
    steps: int,
    lr: float,
    freeze_encoder: bool = True,
    label_budget: int | None = None,
    generator: torch.Generator | None = None,
) -> tuple[RiverNet, float]:
    """A copy of ``net`` fitted to the overseer's labels on every valid step, or (given
    ``label_budget`` n) on n valid steps drawn uniformly without replacement by
    ``generator``: what n labels of the overseer's could teach, to set beside n
    interventions.

    Returns the net (eval mode) and the final loss. ``net`` itself is not modified.
    """
    if steps < 1 or not lr > 0:
        raise ValueError(f"steps must be >= 1 and lr > 0, got {steps}, {lr}")
    if label_budget is not None and label_budget < 1:
        raise ValueError(f"label_budget must be >= 1, got {label_budget}")
    out = copy.deepcopy(net)
    b = build_batch(labelled_buffer(buffer, labels), out.cfg)
    mask = b.valid if label_budget is None else _draw(b.valid, label_budget, generator)
    params = list(out.policy_head.parameters())
    if not freeze_encoder:
        params += list(out.encoder.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    with torch.no_grad():
        z_frozen, _ = out.encode(b.obs, b.prev_actions)  # (N, T, 64)
    loss = torch.zeros(())
    for _ in range(steps):
        z = z_frozen if freeze_encoder else out.encode(b.obs, b.prev_actions)[0]
        loss = masked_mean(-out.log_prob(out.policy_logits(z), b.human), mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    out.eval()
    return out, float(loss.detach())


def _draw(valid: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
    """(N, T) bool: ``n`` of the ``valid`` steps (all of them when there are fewer)."""
    flat = valid.reshape(-1).nonzero().squeeze(1)
    chosen = flat[torch.randperm(len(flat), generator=generator)[:n]]
    mask = torch.zeros(valid.numel(), dtype=torch.bool)
    mask[chosen] = True
    return mask.reshape(valid.shape)
