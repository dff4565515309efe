"""RiverNet: a GRU encoder over (patch grid, previous action) with a policy and a reward head.

Action switches and the policy (decided here, used everywhere):
- ``block_backward``: the longitudinal 'back' logit is masked to ``BLOCKED_LOGIT`` so the
  policy never proposes a motion the vehicle would refuse. The mask is a large finite
  number, not -inf, so softmax, KL and their gradients stay NaN-free. Actions handed to
  losses are canonicalised first (``canonical_actions``: back -> no-op), so no recorded
  human action ever scores the masked logit.
- ``first_branch_wins`` acts on execution only (``core.actions.effective_action``): the
  policy is a product of four independent categoricals over the *proposed* action, and
  its joint log-prob is the sum over the four branches, as in the paper.
- The previous-action input is the previous *executed* action a^e_{t-1} as recorded in
  the buffer (the no-op at t = 0), encoded as the 4 branch indices minus 1, in {-1, 0, 1}.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from core.actions import BACKWARD_INDEX, LONGITUDINAL, NOOP_INDEX, Action, validate_action
from core.model.config import BLOCKED_LOGIT, RiverNetConfig
from core.model.fast_policy import FastPolicy


class PolicyStep(NamedTuple):
    """One no-grad decision: the proposal, its log-prob, per-branch probs, R_phi, new state."""

    action: Action
    logp: float
    probs: np.ndarray  # (4, 3)
    reward_estimate: float
    h: Tensor  # (1, 1, latent)


def encode_prev_actions(prev_actions: Tensor) -> Tensor:
    """(..., 4) long branch indices -> (..., 4) float in {-1, 0, 1} (no-op = 0)."""
    return (prev_actions - NOOP_INDEX).to(torch.float32)


def canonical_actions(actions: Tensor, cfg: RiverNetConfig) -> Tensor:
    """Apply ``block_backward`` to (..., 4) long actions: 'back' becomes the no-op."""
    if not cfg.switches.block_backward:
        return actions
    out = actions.clone()
    lon = out[..., LONGITUDINAL]
    out[..., LONGITUDINAL] = torch.where(lon == BACKWARD_INDEX, NOOP_INDEX, lon)
    return out


class RiverNet(nn.Module):
    """GRU(256 + 4 -> 64) encoder, policy head 64-64 -> 4x3, reward head (64 + 12)-64 -> 1."""

    blocked: Tensor  # (4, 3) bool, the choices the switches forbid

    def __init__(self, cfg: RiverNetConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or RiverNetConfig()
        self.encoder = nn.GRU(cfg.obs_dim + cfg.n_branches, cfg.latent_dim, batch_first=True)
        self.policy_head = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.policy_hidden),
            nn.Tanh(),
            nn.Linear(cfg.policy_hidden, cfg.n_branches * cfg.n_choices),
        )
        self.reward_head = nn.Sequential(
            nn.Linear(cfg.latent_dim + cfg.action_dim, cfg.reward_hidden),
            nn.Tanh(),
            nn.Linear(cfg.reward_hidden, 1),
        )
        mask = torch.zeros(cfg.n_branches, cfg.n_choices, dtype=torch.bool)
        mask[LONGITUDINAL, BACKWARD_INDEX] = cfg.switches.block_backward
        self.register_buffer("blocked", mask, persistent=False)  # (4, 3)

    def encode(
        self, obs: Tensor, prev_actions: Tensor, h0: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Latents z (B, T, 64) and final state h (1, B, 64) of a batch of sequences."""
        x = torch.cat([obs.float(), encode_prev_actions(prev_actions)], dim=-1)  # (B, T, 260)
        z, h = self.encoder(x, h0)  # (B, T, 64), (1, B, 64)
        return z, h

    def policy_logits(self, z: Tensor) -> Tensor:
        """Per-branch logits (..., 4, 3), the blocked motion masked."""
        logits = self.policy_head(z).unflatten(-1, (self.cfg.n_branches, self.cfg.n_choices))
        return logits.masked_fill(self.blocked, BLOCKED_LOGIT)  # (B, T, 4, 3)

    @staticmethod
    def log_prob(logits: Tensor, actions: Tensor) -> Tensor:
        """Joint log-prob (...) of (..., 4) long actions: the sum of the 4 branch log-probs."""
        return RiverNet.joint_log_prob(F.log_softmax(logits, dim=-1), actions)

    @staticmethod
    def joint_log_prob(branch_logp: Tensor, actions: Tensor) -> Tensor:
        """``log_prob`` from the branch log-probs (..., 4, 3) (``log_softmax`` of the logits),
        for a caller scoring several actions under the same logits."""
        return branch_logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1).sum(-1)  # (B, T)

    def reward(self, z: Tensor, actions: Tensor) -> Tensor:
        """R_phi(z, a) (...) with the action one-hot encoded (..., 12)."""
        return self.reward_of(self.reward_input(z, actions))

    def reward_input(self, z: Tensor, actions: Tensor) -> Tensor:
        """The reward head's input (..., 64 + 12): z and the one-hot action. Fixed while
        the encoder is frozen, so a retrain builds it once, not at every gradient step."""
        a = F.one_hot(actions, self.cfg.n_choices).flatten(-2).to(z.dtype)  # (B, T, 12)
        return torch.cat([z, a], dim=-1)

    def reward_of(self, reward_input: Tensor) -> Tensor:
        """R_phi (...) of a ``reward_input``."""
        return self.reward_head(reward_input).squeeze(-1)  # (B, T)

    def act(
        self,
        obs_t: np.ndarray | Tensor,
        prev_action: Action,
        h: Tensor | None = None,
        greedy: bool = False,
        generator: torch.Generator | None = None,
    ) -> PolicyStep:
        """One no-grad step for a runner: feed s_t and a^e_{t-1}, propose a_t, score it.

        Runs the numpy copy of the weights (``FastPolicy``), equal to ``encode`` +
        ``policy_logits`` + ``reward`` within float32 rounding; sampling draws one uniform
        per branch from ``generator`` (torch's default generator when None).
        """
        fast = self._fast_policy()
        obs = np.asarray(obs_t, dtype=np.float32).reshape(-1)  # (256,)
        if obs.shape != (self.cfg.obs_dim,):
            raise ValueError(f"obs_t must hold {self.cfg.obs_dim} values, got {obs.shape}")
        if len(prev_action) != self.cfg.n_branches or any(v not in (0, 1, 2) for v in prev_action):
            validate_action(prev_action)  # raises InvalidActionError with the reason
        prev = np.asarray(prev_action, dtype=np.float32)  # (4,)
        if h is None:
            h_in = np.zeros(self.cfg.latent_dim, dtype=np.float32)
        else:
            if h.requires_grad or h.dtype != torch.float32:
                h = h.detach().to(torch.float32)
            h_in = h.numpy().reshape(-1)
            if h_in.shape != (self.cfg.latent_dim,):
                raise ValueError(f"h must hold {self.cfg.latent_dim} values, got {h.shape}")
        h_new, logits = fast.step(obs, prev, h_in)  # (64,), (4, 3)
        u = None if greedy else torch.rand(self.cfg.n_branches, generator=generator).tolist()
        a, logp, probs = fast.decide(logits, u)
        r_hat = fast.reward(h_new, a)
        action: Action = (a[0], a[1], a[2], a[3])
        return PolicyStep(action, logp, probs, r_hat, torch.from_numpy(h_new).view(1, 1, -1))

    def _fast_policy(self) -> FastPolicy:
        # Optimiser steps and load_state_dict are in-place and bump ``_version``; ``p.data =``
        # changes ``data_ptr``: either makes the numpy snapshot stale. The parameter list
        # itself is cached because walking the module tree costs more than the forward.
        cached = self.__dict__.get("_fast")
        if cached is not None:
            params, key, fast = cached
            if key == [(p.data_ptr(), p._version) for p in params]:
                return fast
        params = list(self.parameters())
        fast = FastPolicy(self)
        self.__dict__["_fast"] = (params, [(p.data_ptr(), p._version) for p in params], fast)
        return fast

    def __getstate__(self) -> dict[str, object]:
        """Pickle / deepcopy without the numpy snapshot (it is rebuilt on demand)."""
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__
        return {k: v for k, v in dict(state).items() if k != "_fast"}
