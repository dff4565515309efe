"""A numpy copy of RiverNet's single-step path, for runners (policy forward <= 0.1 ms).

Torch's per-call overhead makes one GRU step + two MLPs cost ~0.5 ms at batch 1; the
same arithmetic in float32 numpy costs a few tens of microseconds. ``FastPolicy`` is a
read-only snapshot of the weights; ``RiverNet.act`` rebuilds it whenever a parameter
changes (tracked by storage pointer and torch's in-place version counter).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from torch import nn

from core.actions import NOOP_INDEX
from core.model.config import BLOCKED_LOGIT

if TYPE_CHECKING:
    from core.model.river_net import RiverNet


def _np(t: object) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32, copy=True)  # type: ignore[attr-defined]


def _linear(m: nn.Module) -> nn.Linear:
    if not isinstance(m, nn.Linear):
        raise TypeError(f"expected nn.Linear in a RiverNet head, got {type(m).__name__}")
    return m


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


class FastPolicy:
    """float32 numpy GRU cell + policy head + reward head with RiverNet's weights."""

    def __init__(self, net: RiverNet) -> None:
        cfg = net.cfg
        g = net.encoder
        self.latent = cfg.latent_dim
        self.shape = (cfg.n_branches, cfg.n_choices)
        w_ih = _np(g.weight_ih_l0)  # (3H, 256 + 4), gate order r, z, n as in torch
        self.w_obs = np.ascontiguousarray(w_ih[:, : cfg.obs_dim].T)  # (256, 3H)
        self.w_prev = np.ascontiguousarray(w_ih[:, cfg.obs_dim :].T)  # (4, 3H)
        self.b_ih = _np(g.bias_ih_l0)  # (3H,)
        self.w_hh = np.ascontiguousarray(_np(g.weight_hh_l0).T)  # (H, 3H)
        self.b_hh = _np(g.bias_hh_l0)  # (3H,)
        p1, p2 = _linear(net.policy_head[0]), _linear(net.policy_head[2])
        self.p1_w, self.p1_b = np.ascontiguousarray(_np(p1.weight).T), _np(p1.bias)
        self.p2_w, self.p2_b = np.ascontiguousarray(_np(p2.weight).T), _np(p2.bias)
        r1, r2 = _linear(net.reward_head[0]), _linear(net.reward_head[2])
        w = _np(r1.weight).T  # (H + 12, hidden)
        self.r1_wz = np.ascontiguousarray(w[: cfg.latent_dim])  # (H, hidden)
        self.r1_wa = np.ascontiguousarray(w[cfg.latent_dim :])  # (12, hidden)
        self.r1_b = _np(r1.bias)
        self.r2_w, self.r2_b = _np(r2.weight)[0], float(r2.bias.item())
        self.blocked = net.blocked.cpu().numpy().copy()  # (4, 3) bool
        self.blocked_logit = np.float32(BLOCKED_LOGIT)
        self.rows = np.arange(cfg.n_branches)
        self.row_offset = self.rows * cfg.n_choices

    def step(
        self, obs: np.ndarray, prev_action: np.ndarray, h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """New state h' (H,) and logits (4, 3) from obs (256,), a^e_{t-1} (4,), h (H,)."""
        H = self.latent
        gi = obs @ self.w_obs + (prev_action - NOOP_INDEX) @ self.w_prev + self.b_ih  # (3H,)
        gh = h @ self.w_hh + self.b_hh  # (3H,)
        r = _sigmoid(gi[:H] + gh[:H])
        u = _sigmoid(gi[H : 2 * H] + gh[H : 2 * H])
        n = np.tanh(gi[2 * H :] + r * gh[2 * H :])
        h_new = ((1.0 - u) * n + u * h).astype(np.float32)  # (H,)
        logits = (np.tanh(h_new @ self.p1_w + self.p1_b) @ self.p2_w + self.p2_b).reshape(
            self.shape
        )  # (4, 3)
        logits[self.blocked] = self.blocked_logit
        return h_new, logits

    def reward(self, z: np.ndarray, action: np.ndarray) -> float:
        """R_phi(z, a) for one latent (H,) and one action (4,) of branch indices."""
        # The one-hot product picks one row of r1_wa per branch.
        rows = self.row_offset + action
        hidden = np.tanh(z @ self.r1_wz + self.r1_wa[rows].sum(0) + self.r1_b)
        return float(hidden @ self.r2_w + self.r2_b)
