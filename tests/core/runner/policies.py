"""Hand-set networks for tests that need a policy whose proposals are known."""

from __future__ import annotations

import torch

from core.actions import NOOP_INDEX
from core.model import RiverNet


def forward_net() -> RiverNet:
    """A RiverNet whose policy all but always proposes 'forward' (a reckless pilot)."""
    torch.manual_seed(0)
    net = RiverNet()
    last = net.policy_head[2]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        bias = torch.full((4, 3), -8.0)
        bias[:, NOOP_INDEX] = 8.0
        bias[2] = torch.tensor([8.0, -8.0, -8.0])  # longitudinal: forward
        last.bias.copy_(bias.flatten())
    return net
