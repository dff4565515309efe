"""Novice pretraining: recurrent PPO on procedural training rivers with the true reward.

The paper starts HITL learning from a novice trained by on-policy trust-region RL
(FOCOPS in OmniSafe) on the simulator's submodular reward. Here that is a PPO-clip run
over whole episodes with the recurrent ``RiverNet`` (the learner: ``core.learn.ppo``):

- Rollouts fly training rivers only (``core.learn.seeds.TRAIN_RIVER_SEEDS``); the
  evaluation rivers are never seen.
- The run stops at a fixed iteration count, a wall-clock budget, or as soon as the
  mean training coverage reaches ``target_coverage``: the point is a *novice*, clearly
  better than random and clearly short of the scripted overseer.

The novice's evaluation table and manifest are ``core.learn.novice_manifest``'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from core.actions import Action
from core.learn.ppo import Trajectory, ValueCritic, build_ppo_batch, ppo_update
from core.learn.rollout import make_env_factory
from core.learn.seeds import check_train_seeds, train_river_seed
from core.model import RiverNet, RiverNetConfig
from core.runner import PolicySlot, Proposal, Unreviewed, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv


class PretrainConfigError(ValueError):
    """A pretraining setting that cannot be used; the message says which and why."""


@dataclass(frozen=True)
class PretrainConfig:
    """Everything that decides a pretraining run (recorded in the checkpoint)."""

    seed: int = 0
    iterations: int = 30
    max_minutes: float = 7.0  # wall-clock budget of the training loop (evaluation apart)
    episodes_per_iteration: int = 8
    preset: str = "medium"
    max_steps: int = 500  # episode step limit (the simulator's default)
    n_train_rivers: int = 16
    lr: float = 3e-4  # the authors' Adam step
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    epochs: int = 4
    minibatch_episodes: int = 4
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    reward_coef: float = 1.0
    max_grad_norm: float = 0.5
    target_coverage: float | None = None  # stop early once training coverage reaches it
    critic_hidden: int = 64
    threads: int = 2

    def __post_init__(self) -> None:
        ints = (
            "iterations",
            "episodes_per_iteration",
            "n_train_rivers",
            "epochs",
            "minibatch_episodes",
            "critic_hidden",
            "threads",
            "max_steps",
        )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PretrainConfigError(f"seed must be a non-negative integer, got {self.seed!r}")
        for name in ints:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise PretrainConfigError(f"{name} must be a positive integer, got {v!r}")
        positive = ("max_minutes", "lr", "clip", "max_grad_norm")
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise PretrainConfigError(f"{name} must be a positive number, got {v!r}")
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise PretrainConfigError(f"{name} must be in [0, 1], got {v!r}")
        for name in ("entropy_coef", "value_coef", "reward_coef"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise PretrainConfigError(f"{name} must be a non-negative number, got {v!r}")
        if self.target_coverage is not None and not 0.0 < self.target_coverage <= 1.0:
            raise PretrainConfigError(
                f"target_coverage must be in (0, 1] or None, got {self.target_coverage!r}"
            )
        try:
            RiverConfig(preset=self.preset, max_steps=self.max_steps)
        except ValueError as e:
            raise PretrainConfigError(str(e)) from e
        check_train_seeds(self.train_river_seeds())

    def train_river_seeds(self) -> list[int]:
        """The training rivers this run cycles through."""
        return [train_river_seed(self.seed, k) for k in range(self.n_train_rivers)]


@dataclass(frozen=True)
class IterationStats:
    """What one PPO iteration saw and did."""

    iteration: int
    mean_reward: float
    mean_coverage: float
    mean_steps: float
    policy_loss: float
    value_loss: float
    reward_loss: float
    entropy: float
    approx_kl: float
    seconds: float


@dataclass
class PretrainResult:
    """The trained novice and the record of how it got there."""

    net: RiverNet
    config: PretrainConfig
    history: list[IterationStats] = field(default_factory=list)
    stop_reason: str = ""
    train_seconds: float = 0.0


class RunStreamSlot(PolicySlot):
    """The learner's policy, sampling from the run's one stream.

    The loop seeds a generator per episode; a pretraining run draws its samples from one
    generator seeded once, continued from episode to episode, so that a seed names the
    whole run (and the runs made before collection went through the loop are reproduced).
    """

    def __init__(self, net: RiverNet, stream: torch.Generator) -> None:
        super().__init__(net)
        self.stream = stream

    def propose(
        self,
        obs: np.ndarray,
        prev_executed: Action,
        h: Tensor | None,
        *,
        greedy: bool,
        generator: torch.Generator,
    ) -> tuple[Proposal, Tensor]:
        """The proposal sampled from the run's stream (the loop's ``generator`` unused)."""
        return super().propose(obs, prev_executed, h, greedy=greedy, generator=self.stream)


def pretrain(
    cfg: PretrainConfig,
    *,
    net_config: RiverNetConfig | None = None,
    progress: bool = True,
    env_factory: Callable[[int], RiverEnv] | None = None,
    on_iteration: Callable[[IterationStats, RiverNet], None] | None = None,
) -> PretrainResult:
    """Train a novice RiverNet with PPO on the training rivers; see the module docstring.

    ``on_iteration(stats, net)`` is called after every iteration (for logging or
    snapshots); ``env_factory`` maps a training river seed to its environment.
    """
    # Seeding and the thread count are process-wide in torch: set them for the run only,
    # so a caller (a test, the worker) gets its own RNG state and threads back.
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(cfg.threads)
        try:
            return _pretrain_loop(cfg, net_config, progress, env_factory, on_iteration)
        finally:
            torch.set_num_threads(threads)


def _pretrain_loop(
    cfg: PretrainConfig,
    net_config: RiverNetConfig | None,
    progress: bool,
    env_factory: Callable[[int], RiverEnv] | None,
    on_iteration: Callable[[IterationStats, RiverNet], None] | None,
) -> PretrainResult:
    start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    sampling = torch.Generator().manual_seed(cfg.seed)
    river_seeds = cfg.train_river_seeds()
    check_train_seeds(river_seeds)
    factory = env_factory or make_env_factory(cfg.preset, max_steps=cfg.max_steps)
    net = RiverNet(net_config or RiverNetConfig())
    critic = ValueCritic(net.cfg.latent_dim, cfg.critic_hidden)
    policy = RunStreamSlot(net, sampling)  # optimiser steps update ``net`` in place
    optimiser = torch.optim.Adam([*net.parameters(), *critic.parameters()], lr=cfg.lr)
    result = PretrainResult(net=net, config=cfg)
    budget_s = cfg.max_minutes * 60.0
    bar = tqdm(range(cfg.iterations), desc="pretrain", unit="it", disable=not progress)
    result.stop_reason = f"iterations ({cfg.iterations})"
    episode_index = 0
    for it in bar:
        t0 = time.perf_counter()
        episodes = []
        for _ in range(cfg.episodes_per_iteration):
            river = river_seeds[episode_index % len(river_seeds)]
            episode_index += 1
            ic_seed = int(rng.integers(0, 2**31 - 1))
            # On-policy: nobody oversees, every sampled proposal flies.
            rig = sim_rig(factory(river), Unreviewed(), ic_seed=ic_seed)
            episodes.append(Trajectory.from_episode(fly_episode(rig, policy)))
        batch = build_ppo_batch(net, critic, episodes, cfg)
        losses = ppo_update(net, critic, optimiser, batch, cfg)
        stats = IterationStats(
            iteration=it,
            mean_reward=float(np.mean([e.rewards.sum() for e in episodes])),
            mean_coverage=float(np.mean([e.coverage for e in episodes])),
            mean_steps=float(np.mean([e.length for e in episodes])),
            policy_loss=losses["policy"],
            value_loss=losses["value"],
            reward_loss=losses["reward"],
            entropy=losses["entropy"],
            approx_kl=losses["approx_kl"],
            seconds=time.perf_counter() - t0,
        )
        result.history.append(stats)
        if on_iteration is not None:
            on_iteration(stats, net)
        bar.set_postfix(
            reward=f"{stats.mean_reward:.1f}",
            cov=f"{stats.mean_coverage:.3f}",
            steps=f"{stats.mean_steps:.0f}",
        )
        if cfg.target_coverage is not None and stats.mean_coverage >= cfg.target_coverage:
            result.stop_reason = f"target coverage {cfg.target_coverage} reached"
            break
        if time.perf_counter() - start > budget_s:
            result.stop_reason = f"time budget ({cfg.max_minutes} min)"
            break
    bar.close()
    net.eval()
    result.train_seconds = time.perf_counter() - start
    return result
