"""Deliberately broken candidates for the validation gate, each built from a real net.

Every one keeps the reference's architecture (so only the gate's flights can catch it):
- ``always_up``: the vertical branch always proposes 'up' (and, first branch winning,
  nothing else ever acts): the issue's collapsed retrain, out of the volume at the top;
- ``always_hold``: every branch always proposes the no-op;
- ``random_weights``: every parameter freshly initialised (seeded);
- ``mirrored``: the reference's policy with yaw and lateral left <-> right swapped, so it
  flies the mirror image of what the reference would.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch

from core.actions import NOOP_INDEX
from core.model import RiverNet

VERTICAL, YAW, LONGITUDINAL, LATERAL = range(4)
UP = 0
N_CHOICES = 3


def _last_layer(net: RiverNet) -> torch.nn.Linear:
    layer = net.policy_head[-1]
    assert isinstance(layer, torch.nn.Linear)
    return layer


def _constant_policy(reference: RiverNet, choice: dict[int, int]) -> RiverNet:
    """Logits that ignore the observation: +20 on ``choice[branch]``, 0 elsewhere."""
    net = copy.deepcopy(reference)
    layer = _last_layer(net)
    with torch.no_grad():
        layer.weight.zero_()
        bias = torch.zeros(4, N_CHOICES)
        for branch, index in choice.items():
            bias[branch, index] = 20.0
        layer.bias.copy_(bias.flatten())
    return net


def always_up(reference: RiverNet) -> RiverNet:
    """Vertical 'up' at every step; the other branches as the no-op."""
    return _constant_policy(
        reference, {VERTICAL: UP, YAW: NOOP_INDEX, LONGITUDINAL: NOOP_INDEX, LATERAL: NOOP_INDEX}
    )


def always_hold(reference: RiverNet) -> RiverNet:
    """The no-op on every branch at every step."""
    return _constant_policy(reference, {b: NOOP_INDEX for b in range(4)})


def random_weights(reference: RiverNet, seed: int = 0) -> RiverNet:
    """A freshly initialised net of the same config."""
    torch.manual_seed(seed)
    return RiverNet(reference.cfg)


def mirrored(reference: RiverNet) -> RiverNet:
    """Yaw and lateral logits left <-> right: the reference's decisions, mirrored."""
    net = copy.deepcopy(reference)
    layer = _last_layer(net)
    order = torch.arange(4 * N_CHOICES).view(4, N_CHOICES)
    for branch in (YAW, LATERAL):
        order[branch] = order[branch].flip(0)
    with torch.no_grad():
        layer.weight.copy_(layer.weight[order.flatten()])
        layer.bias.copy_(layer.bias[order.flatten()])
    return net


BROKEN: dict[str, Callable[[RiverNet], RiverNet]] = {
    "always_up": always_up,
    "always_hold": always_hold,
    "random_weights": random_weights,
    "mirrored": mirrored,
}
