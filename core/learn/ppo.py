"""PPO-clip over whole recurrent episodes, CleanRL-style: GAE, the clipped surrogate, one update.

Pretraining's learner (``core.learn.pretrain`` flies the episodes and runs the iterations).
Advantages are GAE over each episode from a small value critic, ``ValueCritic``, that
reads RiverNet's latent z. The paper's architecture has no critic (its HITL losses use
the reward head's K-step reward-to-go instead); the critic lives outside RiverNet, is
trained only here and is discarded, so the checkpoint is exactly the paper's
architecture. Bootstrapping a critic is the standard, lower-variance choice for a
500-step RL run; the HITL retraining never depends on it. The reward head regresses the
true immediate reward (1 for a new segment, else 0) with an MSE on the executed actions,
so the HITL methods start from a meaningful R_phi.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from core.end_reasons import EndReason
from core.model import RiverNet
from core.runner import Episode

LOSS_NAMES = ("policy", "value", "reward", "entropy", "approx_kl")


class PpoSettings(Protocol):
    """The hyperparameters a PPO update reads (``PretrainConfig`` has them all)."""

    @property
    def gamma(self) -> float: ...
    @property
    def gae_lambda(self) -> float: ...
    @property
    def clip(self) -> float: ...
    @property
    def epochs(self) -> int: ...
    @property
    def minibatch_episodes(self) -> int: ...
    @property
    def entropy_coef(self) -> float: ...
    @property
    def value_coef(self) -> float: ...
    @property
    def reward_coef(self) -> float: ...
    @property
    def max_grad_norm(self) -> float: ...


class ValueCritic(nn.Module):
    """V(z): a small MLP on RiverNet's latent, used for GAE during pretraining only."""

    def __init__(self, latent_dim: int, hidden: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(latent_dim, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def forward(self, z: Tensor) -> Tensor:
        """(..., latent) -> (...) state values."""
        return self.mlp(z).squeeze(-1)


@dataclass
class Trajectory:
    """One on-policy episode as PPO reads it: T decided steps plus the observation after
    the last one."""

    obs: np.ndarray  # (T + 1, 256) uint8
    actions: np.ndarray  # (T, 4) int64, proposed = executed (no overseer here)
    rewards: np.ndarray  # (T,) float32, true immediate reward
    terminated: bool  # False when cut by MaxStepReached (then bootstrap from V(s_T))
    coverage: float
    end_reason: str

    @property
    def length(self) -> int:
        """Number of decided steps T."""
        return len(self.actions)

    @classmethod
    def from_episode(cls, episode: Episode) -> Trajectory:
        """The arrays of a flown episode (its executed actions and true rewards)."""
        if episode.end_reason is None or episode.final_obs is None:
            raise ValueError("PPO learns from whole episodes; this one was stopped first")
        steps = episode.history
        return cls(
            obs=np.stack([*(s.obs for s in steps), episode.final_obs]).astype(np.uint8),
            actions=np.asarray([s.executed_action for s in steps], dtype=np.int64),
            rewards=np.asarray([s.true_reward or 0.0 for s in steps], dtype=np.float32),
            # The step limit truncates (V(s_T) bootstraps); every other ending terminates.
            terminated=episode.end_reason is not EndReason.MAX_STEP_REACHED,
            coverage=episode.coverage,
            end_reason=str(episode.end_reason),
        )


@dataclass(frozen=True)
class Batch:
    """A padded batch of episodes for the recurrent forward pass."""

    obs: Tensor  # (B, T + 1, 256) float
    prev: Tensor  # (B, T + 1, 4) long, a^e_{t-1} (no-op at t = 0)
    actions: Tensor  # (B, T, 4) long
    rewards: Tensor  # (B, T)
    mask: Tensor  # (B, T) bool, real steps
    advantages: Tensor  # (B, T)
    returns: Tensor  # (B, T)
    old_logp: Tensor  # (B, T)

    def subset(self, idx: Tensor) -> Batch:
        """The episodes ``idx`` of this batch (a minibatch)."""
        return Batch(
            self.obs[idx],
            self.prev[idx],
            self.actions[idx],
            self.rewards[idx],
            self.mask[idx],
            self.advantages[idx],
            self.returns[idx],
            self.old_logp[idx],
        )


def gae(
    rewards: np.ndarray, values: np.ndarray, terminated: bool, gamma: float, lam: float
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and returns of one episode.

    ``values`` has T + 1 entries (V(s_0..s_T)); V(s_T) bootstraps a truncated episode and
    is ignored for a terminated one.
    """
    T = len(rewards)
    if values.shape != (T + 1,):
        raise ValueError(f"values must have {T + 1} entries, got {values.shape}")
    adv = np.zeros(T, dtype=np.float64)
    last = 0.0
    for t in reversed(range(T)):
        terminal = terminated and t == T - 1
        next_value = 0.0 if terminal else float(values[t + 1])
        delta = float(rewards[t]) + gamma * next_value - float(values[t])
        last = delta + gamma * lam * (0.0 if terminal else last)
        adv[t] = last
    return adv, adv + values[:T]


def _pad(episodes: Sequence[Trajectory]) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    B = len(episodes)
    T = max(e.length for e in episodes)
    obs = torch.zeros(B, T + 1, episodes[0].obs.shape[1])
    prev = torch.full((B, T + 1, 4), 1, dtype=torch.long)
    actions = torch.full((B, T, 4), 1, dtype=torch.long)
    rewards = torch.zeros(B, T)
    mask = torch.zeros(B, T, dtype=torch.bool)
    for i, e in enumerate(episodes):
        n = e.length
        obs[i, : n + 1] = torch.from_numpy(e.obs.astype(np.float32))
        a = torch.from_numpy(e.actions)
        actions[i, :n] = a
        prev[i, 1 : n + 1] = a  # the GRU sees the executed action of the step before
        rewards[i, :n] = torch.from_numpy(e.rewards)
        mask[i, :n] = True
    return obs, prev, actions, rewards, mask


def build_ppo_batch(
    net: RiverNet, critic: ValueCritic, episodes: Sequence[Trajectory], cfg: PpoSettings
) -> Batch:
    """Pad the episodes and attach old log-probs, GAE advantages (normalised) and returns."""
    obs, prev, actions, rewards, mask = _pad(episodes)
    with torch.no_grad():
        z, _ = net.encode(obs, prev)  # (B, T + 1, 64)
        old_logp = net.log_prob(net.policy_logits(z[:, :-1]), actions)  # (B, T)
        values = critic(z).numpy()  # (B, T + 1)
    adv = torch.zeros_like(rewards)
    ret = torch.zeros_like(rewards)
    for i, e in enumerate(episodes):
        n = e.length
        a_i, r_i = gae(e.rewards, values[i, : n + 1], e.terminated, cfg.gamma, cfg.gae_lambda)
        adv[i, :n] = torch.from_numpy(a_i).float()
        ret[i, :n] = torch.from_numpy(r_i).float()
    valid = adv[mask]
    adv = torch.where(mask, (adv - valid.mean()) / (valid.std() + 1e-8), torch.zeros_like(adv))
    return Batch(obs, prev, actions, rewards, mask, adv, ret, old_logp)


def ppo_losses(net: RiverNet, critic: ValueCritic, batch: Batch, clip: float) -> dict[str, Tensor]:
    """PPO-clip policy loss, critic MSE, reward-head MSE, entropy and approximate KL."""
    z, _ = net.encode(batch.obs, batch.prev)  # (B, T + 1, 64)
    zt = z[:, :-1]  # (B, T, 64)
    logits = net.policy_logits(zt)  # (B, T, 4, 3)
    logp = net.log_prob(logits, batch.actions)  # (B, T)
    ratio = torch.exp(logp - batch.old_logp)
    m = batch.mask.float()
    n = m.sum().clamp(min=1.0)
    # The clipped surrogate: the two terms and their min, as in the PPO paper.
    surrogate = torch.min(
        ratio * batch.advantages, ratio.clamp(1 - clip, 1 + clip) * batch.advantages
    )
    policy_loss = -(surrogate * m).sum() / n
    value_loss = (((critic(zt) - batch.returns) ** 2) * m).sum() / n
    reward_loss = (((net.reward(zt, batch.actions) - batch.rewards) ** 2) * m).sum() / n
    p = F.softmax(logits, dim=-1)
    entropy_per = -(p * F.log_softmax(logits, dim=-1)).sum(-1).sum(-1)  # (B, T)
    entropy = (entropy_per * m).sum() / n
    approx_kl = ((batch.old_logp - logp) * m).sum() / n
    return {
        "policy": policy_loss,
        "value": value_loss,
        "reward": reward_loss,
        "entropy": entropy,
        "approx_kl": approx_kl,
    }


def ppo_update(
    net: RiverNet,
    critic: ValueCritic,
    optimiser: torch.optim.Optimizer,
    batch: Batch,
    cfg: PpoSettings,
) -> dict[str, float]:
    """``cfg.epochs`` passes over shuffled minibatches of episodes; the mean of each loss.

    The shuffles draw from torch's default generator (the run seeds it).
    """
    params = [p for group in optimiser.param_groups for p in group["params"]]
    sums = dict.fromkeys(LOSS_NAMES, 0.0)
    n_updates = 0
    n_episodes = batch.obs.shape[0]
    for _ in range(cfg.epochs):
        order = torch.randperm(n_episodes)
        for lo in range(0, n_episodes, cfg.minibatch_episodes):
            losses = ppo_losses(
                net, critic, batch.subset(order[lo : lo + cfg.minibatch_episodes]), cfg.clip
            )
            loss = (
                losses["policy"]
                + cfg.value_coef * losses["value"]
                + cfg.reward_coef * losses["reward"]
                - cfg.entropy_coef * losses["entropy"]
            )
            optimiser.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optimiser.step()
            for k in sums:
                sums[k] += float(losses[k].detach())
            n_updates += 1
    return {k: v / n_updates for k, v in sums.items()}
