"""Novice pretraining: recurrent PPO on procedural training rivers with the true reward.

The paper starts HITL learning from a novice trained by on-policy trust-region RL
(FOCOPS in OmniSafe) on the simulator's submodular reward. Here that is a PPO-clip run
over whole episodes with the recurrent ``RiverNet``:

- Rollouts fly training rivers only (``core.learn.seeds.TRAIN_RIVER_SEEDS``); the
  evaluation rivers are never seen.
- Advantages are GAE over each episode from a small value critic, ``ValueCritic``, that
  reads RiverNet's latent z. The paper's architecture has no critic (its HITL losses
  use the reward head's K-step reward-to-go instead); the critic lives outside
  RiverNet, is trained only here and is discarded, so the checkpoint is exactly the
  paper's architecture. Bootstrapping a critic is the standard, lower-variance choice
  for a 500-step RL run; the HITL retraining never depends on it.
- The reward head regresses the true immediate reward (1 for a new segment, else 0)
  with an MSE on the executed actions, so the HITL methods start from a meaningful R_phi.
- The run stops at a fixed iteration count, a wall-clock budget, or as soon as the
  mean training coverage reaches ``target_coverage``: the point is a *novice*, clearly
  better than random and clearly short of the scripted overseer.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from core.actions import NOOP, Action
from core.learn.rollout import (
    EvalResult,
    evaluate_overseer_alone,
    evaluate_policy,
    evaluate_random,
    make_env_factory,
)
from core.learn.seeds import (
    TRAIN_RIVER_SEEDS,
    EpisodeSpec,
    check_train_seeds,
    novice_eval_specs,
    train_river_seed,
)
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import CheckpointMeta, save_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.sim import RiverConfig, RiverEnv

METHOD = "pretrain-ppo"
MANIFEST_VERSION = 1
# Manifest metrics key -> controller name in its table.
NOVICE_TABLE_KEYS = {
    "novice_sampled": "novice (sampled)",
    "novice_greedy": "novice (greedy)",
    "random": "random",
    "overseer_alone": "overseer-alone",
    "novice_with_overseer": "novice + overseer",
}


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


class ValueCritic(nn.Module):
    """V(z): a small MLP on RiverNet's latent, used for GAE during pretraining only."""

    def __init__(self, latent_dim: int, hidden: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(latent_dim, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def forward(self, z: Tensor) -> Tensor:
        """(..., latent) -> (...) state values."""
        return self.mlp(z).squeeze(-1)


@dataclass
class Episode:
    """One on-policy episode: T decided steps plus the observation after the last one."""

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


def collect_episode(
    env: RiverEnv, net: RiverNet, ic_seed: int, generator: torch.Generator
) -> Episode:
    """Fly one episode with the policy sampling its proposals (no overseer)."""
    obs, _ = env.reset(seed=ic_seed)
    observations = [np.asarray(obs, dtype=np.uint8)]
    actions: list[Action] = []
    rewards: list[float] = []
    prev: Action = NOOP
    h: Tensor | None = None
    while True:
        step = net.act(obs, prev, h, greedy=False, generator=generator)
        h = step.h
        obs, reward, terminated, truncated, info = env.step(step.action)
        observations.append(np.asarray(obs, dtype=np.uint8))
        actions.append(step.action)
        rewards.append(float(reward))
        prev = step.action
        if terminated or truncated:
            return Episode(
                obs=np.stack(observations),
                actions=np.asarray(actions, dtype=np.int64),
                rewards=np.asarray(rewards, dtype=np.float32),
                terminated=bool(terminated),
                coverage=float(info["coverage"]),
                end_reason=str(info["end_reason"]),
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


def _pad(episodes: Sequence[Episode]) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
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


def build_batch(
    net: RiverNet, critic: ValueCritic, episodes: Sequence[Episode], cfg: PretrainConfig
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


def _subset(batch: Batch, idx: Tensor) -> Batch:
    return Batch(
        batch.obs[idx],
        batch.prev[idx],
        batch.actions[idx],
        batch.rewards[idx],
        batch.mask[idx],
        batch.advantages[idx],
        batch.returns[idx],
        batch.old_logp[idx],
    )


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
    params = list(net.parameters()) + list(critic.parameters())
    optimiser = torch.optim.Adam(params, lr=cfg.lr)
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
            episodes.append(collect_episode(factory(river), net, ic_seed, sampling))
        batch = build_batch(net, critic, episodes, cfg)
        sums = {"policy": 0.0, "value": 0.0, "reward": 0.0, "entropy": 0.0, "approx_kl": 0.0}
        n_updates = 0
        for _ in range(cfg.epochs):
            order = torch.randperm(len(episodes))
            for lo in range(0, len(episodes), cfg.minibatch_episodes):
                mb = _subset(batch, order[lo : lo + cfg.minibatch_episodes])
                losses = ppo_losses(net, critic, mb, cfg.clip)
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
        stats = IterationStats(
            iteration=it,
            mean_reward=float(np.mean([e.rewards.sum() for e in episodes])),
            mean_coverage=float(np.mean([e.coverage for e in episodes])),
            mean_steps=float(np.mean([e.length for e in episodes])),
            policy_loss=sums["policy"] / n_updates,
            value_loss=sums["value"] / n_updates,
            reward_loss=sums["reward"] / n_updates,
            entropy=sums["entropy"] / n_updates,
            approx_kl=sums["approx_kl"] / n_updates,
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


# --------------------------------------------------------------- novice + manifest
@dataclass(frozen=True)
class NoviceMetrics:
    """The novice beside a random policy and the scripted overseer flying alone, plus the
    novice with the overseer deciding (the HITL data regime of the later experiments)."""

    specs: tuple[EpisodeSpec, ...]
    results: dict[str, EvalResult]  # keyed like NOVICE_TABLE_KEYS, in its order

    def table(self) -> list[dict[str, Any]]:
        """One row per controller: mean episodic reward, coverage, steps, interventions."""
        return [
            {
                "controller": r.name,
                "mean_reward": r.mean_reward,
                "mean_coverage": r.mean_coverage,
                "mean_steps": r.mean_steps,
                "intervention_rate": r.intervention_rate,
            }
            for r in self.results.values()
        ]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record with the per-episode detail."""
        return {
            "preset": "medium",
            "specs": [asdict(s) for s in self.specs],
            "table": self.table(),
            **{key: r.to_dict() for key, r in self.results.items()},
        }


def evaluate_novice(
    net: RiverNet,
    *,
    seed: int = 0,
    specs: Sequence[EpisodeSpec] | None = None,
    env_factory: Callable[[int], RiverEnv] | None = None,
) -> NoviceMetrics:
    """The manifest's evaluation: 20 ICs on evaluation rivers (medium preset).

    Every controller meets the same ICs; episode ``i`` samples with seed ``seed + i``.
    """
    specs = list(specs) if specs is not None else novice_eval_specs()
    factory = env_factory or make_env_factory("medium")
    names = NOVICE_TABLE_KEYS
    results = {
        "novice_sampled": evaluate_policy(
            factory, net, specs, greedy=False, seed=seed, name=names["novice_sampled"]
        ),
        "novice_greedy": evaluate_policy(
            factory, net, specs, greedy=True, seed=seed, name=names["novice_greedy"]
        ),
        "random": evaluate_random(factory, specs, seed=seed),
        "overseer_alone": evaluate_overseer_alone(factory, specs, seed=seed),
        "novice_with_overseer": evaluate_policy(
            factory,
            net,
            specs,
            greedy=False,
            seed=seed,
            overseer=ScriptedOverseer(seed=seed),
            name=names["novice_with_overseer"],
        ),
    }
    return NoviceMetrics(specs=tuple(specs), results=results)


def format_table(metrics: NoviceMetrics) -> str:
    """The metrics table as aligned text."""
    n = len(metrics.specs)
    lines = [
        f"{'controller':<20} {'mean reward':>12} {'mean coverage':>14} {'mean steps':>11}"
        f" {'interventions':>14}   ({n} ICs, medium, evaluation rivers)"
    ]
    for row in metrics.table():
        lines.append(
            f"{row['controller']:<20} {row['mean_reward']:>12.2f} "
            f"{row['mean_coverage']:>14.3f} {row['mean_steps']:>11.1f} "
            f"{row['intervention_rate']:>14.3f}"
        )
    return "\n".join(lines)


def file_sha256(path: Path) -> str:
    """sha256 hex of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _git(repo: Path, *args: str) -> str | None:
    """stdout of ``git -C repo ARGS``, or None when git (or the repository) is not there."""
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout


def git_commit(repo: Path) -> str | None:
    """The repository's HEAD commit, or None when git is not available."""
    out = _git(repo, "rev-parse", "HEAD")
    if out is None:
        return None
    return out.strip() or None


def git_dirty(repo: Path) -> bool | None:
    """Whether ``core/`` has uncommitted changes (None when git is not available): a
    dirty tree means the recorded commit does not fully describe the code that ran."""
    out = _git(repo, "status", "--porcelain", "--", ".")
    return None if out is None else bool(out.strip())


def manifest_path_for(checkpoint: Path) -> Path:
    """The manifest beside a checkpoint: same name, ``.json``."""
    return checkpoint.with_suffix(".json")


def write_novice(
    result: PretrainResult,
    metrics: NoviceMetrics | None,
    out: Path,
    *,
    command: str,
    wall_seconds: float,
) -> Path:
    """Save the checkpoint and its manifest beside it; return the manifest path."""
    cfg = result.config
    hyper = asdict(cfg)
    meta = CheckpointMeta(
        method=METHOD,
        hyperparams=hyper,
        data={
            "preset": cfg.preset,
            "train_river_seeds": cfg.train_river_seeds(),
            "train_river_seed_range": [TRAIN_RIVER_SEEDS.start, TRAIN_RIVER_SEEDS.stop],
            "iterations_run": len(result.history),
            "episodes": len(result.history) * cfg.episodes_per_iteration,
        },
        metrics={} if metrics is None else {"table": metrics.table()},
    )
    digest_payload = save_checkpoint(out, result.net, meta)
    core_dir = Path(__file__).resolve().parents[1]
    manifest = {
        "manifest_version": MANIFEST_VERSION,
        "checkpoint": out.name,
        "sha256": file_sha256(out),
        "payload_sha256": digest_payload,
        "method": METHOD,
        "command": command,
        "seed": cfg.seed,
        "git_commit": git_commit(core_dir),
        "git_core_dirty": git_dirty(core_dir),
        "torch_version": torch.__version__,
        "python_version": platform.python_version(),
        "net_config": result.net.cfg.to_dict(),
        "pretrain_config": hyper,
        "stop_reason": result.stop_reason,
        "iterations_run": len(result.history),
        "train_seconds": result.train_seconds,
        "wall_seconds": wall_seconds,
        "history": [asdict(s) for s in result.history],
        "metrics": None if metrics is None else metrics.to_dict(),
    }
    path = manifest_path_for(out)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)
    return path
