"""A numpy copy of RiverNet's single-step path, for runners (policy forward <= 0.1 ms).

Torch's per-call overhead makes one GRU step + two MLPs cost ~0.5 ms at batch 1; the
same arithmetic in float32 numpy, with the 12 per-branch numbers handled in plain
Python, costs a few tens of microseconds. ``FastPolicy`` is a read-only snapshot of
the weights; ``RiverNet.act`` rebuilds it whenever a parameter changes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from torch import Tensor, nn

from core.actions import NOOP_INDEX
from core.model.config import BLOCKED_LOGIT

if TYPE_CHECKING:
    from core.model.river_net import RiverNet


def _np(t: Tensor | nn.Module) -> np.ndarray:
    # A module's parameters are typed "Tensor | Module" (``nn.Module.__getattr__``).
    if not isinstance(t, Tensor):
        raise TypeError(f"expected a tensor in a RiverNet layer, got {type(t).__name__}")
    return t.detach().cpu().numpy().astype(np.float32, copy=True)


def _linear(m: nn.Module) -> nn.Linear:
    if not isinstance(m, nn.Linear):
        raise TypeError(f"expected nn.Linear in a RiverNet head, got {type(m).__name__}")
    return m


class FastPolicy:
    """float32 numpy GRU cell + policy head + reward head with RiverNet's weights."""

    def __init__(self, net: RiverNet) -> None:
        cfg = net.cfg
        g = net.encoder
        H = self.latent = cfg.latent_dim
        self.n_branches, self.n_choices = cfg.n_branches, cfg.n_choices
        w_ih = _np(g.weight_ih_l0).T  # (256 + 4, 3H), gate order r, z, n as in torch
        w_hh = _np(g.weight_hh_l0).T  # (H, 3H)
        b_ih, b_hh = _np(g.bias_ih_l0), _np(g.bias_hh_l0)  # (3H,)
        # One matmul per step: [obs, a_prev, h] @ W -> [r,z pre-activations | W_in x | W_hn h]
        # (the n gate needs its input and recurrent parts apart).
        D = cfg.obs_dim + cfg.n_branches
        W = np.zeros((D + H, 4 * H), dtype=np.float32)
        W[:D, : 2 * H], W[D:, : 2 * H] = w_ih[:, : 2 * H], w_hh[:, : 2 * H]
        W[:D, 2 * H : 3 * H], W[D:, 3 * H :] = w_ih[:, 2 * H :], w_hh[:, 2 * H :]
        self.w_gru = W  # (256 + 4 + H, 4H)
        b = np.concatenate([b_ih[: 2 * H] + b_hh[: 2 * H], b_ih[2 * H :], b_hh[2 * H :]])
        # The encoder sees index - 1; folding the -1 into the bias saves an op per step.
        self.b_gru = b - NOOP_INDEX * W[cfg.obs_dim : D].sum(0)  # (4H,)
        p1, p2 = _linear(net.policy_head[0]), _linear(net.policy_head[2])
        self.p1_w, self.p1_b = np.ascontiguousarray(_np(p1.weight).T), _np(p1.bias)
        self.p2_w, self.p2_b = np.ascontiguousarray(_np(p2.weight).T), _np(p2.bias)
        self.blocked = net.blocked.cpu().numpy().reshape(-1).copy()  # (12,) bool
        # A blocked logit is exactly BLOCKED_LOGIT, as masked_fill gives in torch.
        self.p2_w[:, self.blocked] = 0.0
        self.p2_b[self.blocked] = BLOCKED_LOGIT
        self.blocked_rows = [
            [bool(self.blocked[b * self.n_choices + c]) for c in range(self.n_choices)]
            for b in range(self.n_branches)
        ]
        r1, r2 = _linear(net.reward_head[0]), _linear(net.reward_head[2])
        w = _np(r1.weight).T  # (H + 12, hidden)
        self.r1_wz = np.ascontiguousarray(w[:H])  # (H, hidden)
        self.r1_wa = np.ascontiguousarray(w[H:])  # (12, hidden)
        self.r1_b = _np(r1.bias)
        self.r2_w, self.r2_b = _np(r2.weight)[0], float(r2.bias.item())
        self.row_offset = np.arange(cfg.n_branches) * cfg.n_choices

    def step(
        self, obs: np.ndarray, prev_action: np.ndarray, h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """New state h' (H,) and logits (4, 3) from obs (256,), a^e_{t-1} (4,), h (H,)."""
        H = self.latent
        g = np.concatenate((obs, prev_action, h)) @ self.w_gru + self.b_gru  # (4H,)
        rz = 1.0 / (1.0 + np.exp(-g[: 2 * H]))  # (2H,)
        n = np.tanh(g[2 * H : 3 * H] + rz[:H] * g[3 * H :])  # (H,)
        h_new = n + rz[H:] * (h - n)  # (1 - z) n + z h, (H,)
        logits = np.tanh(h_new @ self.p1_w + self.p1_b) @ self.p2_w + self.p2_b  # (12,)
        return h_new, logits.reshape(self.n_branches, self.n_choices)

    def decide(
        self, logits: np.ndarray, uniforms: list[float] | None
    ) -> tuple[list[int], float, np.ndarray]:
        """Action (greedy when ``uniforms`` is None, else inverse CDF), its log-prob, probs."""
        e = np.exp(logits - logits.max(-1, keepdims=True))  # (4, 3)
        probs = e / e.sum(-1, keepdims=True)  # (4, 3)
        action: list[int] = []
        logp = 0.0
        for b, p in enumerate(probs.tolist()):
            best = max(range(len(p)), key=p.__getitem__)
            if uniforms is None:
                c = best
            else:
                u, c, acc = uniforms[b], 0, p[0]
                while c < len(p) - 1 and u >= acc:
                    c += 1
                    acc += p[c]
                # float rounding of the CDF must never select a masked (zero-prob) choice
                if self.blocked_rows[b][c]:
                    c = best
            action.append(c)
            logp += math.log(p[c])
        return action, logp, probs

    def reward(self, z: np.ndarray, action: list[int]) -> float:
        """R_phi(z, a) for one latent (H,) and one action (4,) of branch indices."""
        # The one-hot code times the weight matrix picks one row of r1_wa per branch.
        rows = self.row_offset + action
        hidden = np.tanh(z @ self.r1_wz + self.r1_wa[rows].sum(0) + self.r1_b)
        return float(hidden @ self.r2_w) + self.r2_b
