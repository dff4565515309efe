"""One seed of the paper's simulated protocol (section Experiments of the paper).

1. Five HITL rollouts of the novice with the scripted overseer, each from a random IC of
   the seed's river, each until termination (``collect_hitl``).
2. Per method, sequential retraining on the cumulative buffer: Cp0 from the novice on
   episode 0, Cp_i from Cp_{i-1} on episodes 0..i (``run_method``).
3. Evaluation 1: Cp_i on IC i; evaluation 2: Cp4 on all five ICs; the novice on every IC
   is the baseline of both (``evaluate_novice``).
4. For SPAR-H, R_phi of the novice and of Cp4 along the recorded episodes 0 and 4.

Evaluation flies the plain policy, no overseer, ``eval_episodes`` sampled episodes per
(checkpoint, IC). Policy sampling is seeded per (seed, IC, repeat), identical for every
method and the novice (common random numbers), so two checkpoints that propose the same
actions fly the same episodes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch

from bench.paper.seeding import protocol_river_seed, stream_seed
from core.actions import NOOP
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, retrain
from core.learn.retrain import RetrainDivergedError
from core.learn.rollout import run_hitl_episode
from core.model import RiverNet
from core.model.checkpoint import load_checkpoint
from core.overseer import OverseerConfig, ScriptedOverseer
from core.sim import InitialCondition, RiverConfig, RiverEnv

MistakeKind = Literal["miss", "random", "either"]
MISTAKE_KINDS: tuple[str, ...] = get_args(MistakeKind)
DEFAULT_MISTAKE_KIND: MistakeKind = OverseerConfig.mistake_kind


@dataclass(frozen=True)
class OnlineSettings:
    """The online deployment scenario (the paper's field protocol, in simulation)."""

    n_sorties: int = 5
    sortie_steps: int = 120  # battery limit per sortie
    retrain_every: int = 10
    window: int = 50  # moving-average window of the intervention rate


@dataclass(frozen=True)
class ProtocolSettings:
    """What one seed of the protocol does; recorded in results.json."""

    preset: str = "medium"
    n_episodes: int = 5
    max_steps: int = 500  # the environment's MaxStepReached limit (HITL and evaluation)
    eval_greedy: bool = False
    # Sampled evaluation episodes per (checkpoint, IC), averaged: the paper flies one; a
    # few more make the comparison less a matter of one sampling draw.
    eval_episodes: int = 5
    online: OnlineSettings | None = field(default_factory=OnlineSettings)
    # The scripted overseer's imperfection (HITL collection and the online scenario): on
    # a needed intervention, with this probability, a mistake of this kind. 0 = the
    # scripted overseer's own near-perfect behaviour.
    overseer_mistake_rate: float = 0.0
    overseer_mistake_kind: MistakeKind = DEFAULT_MISTAKE_KIND

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)

    def overseer_config(self) -> OverseerConfig:
        """The scripted overseer's configuration (``OverseerConfigError`` if unusable)."""
        return OverseerConfig(
            mistake_rate=self.overseer_mistake_rate, mistake_kind=self.overseer_mistake_kind
        )


def quick_settings() -> ProtocolSettings:
    """A genuinely short protocol for smoke tests: short episodes, short sorties."""
    return ProtocolSettings(
        max_steps=40,
        eval_episodes=1,
        online=OnlineSettings(n_sorties=2, sortie_steps=30, retrain_every=10, window=10),
    )


@dataclass
class HitlData:
    """The seed's shared HITL data: ICs, the buffer and the per-episode table."""

    seed: int
    river_seed: int
    ic_seeds: list[int]
    ics: list[InitialCondition]
    buffer: HitlBuffer
    table: list[dict[str, Any]]


def load_net(path: Path) -> RiverNet:
    """The checkpoint's network in eval mode (``CheckpointError`` if unusable)."""
    net = load_checkpoint(path).net
    net.eval()
    return net


def make_env(river_seed: int, settings: ProtocolSettings) -> RiverEnv:
    """The seed's river environment with the protocol's episode limit."""
    return RiverEnv(
        RiverConfig(preset=settings.preset, river_seed=river_seed, max_steps=settings.max_steps)
    )


def draw_initial_conditions(
    env: RiverEnv, seed: int, n: int
) -> tuple[list[int], list[InitialCondition]]:
    """``n`` random ICs of the env's river: the reset seeds and the ICs they draw."""
    rng = np.random.default_rng(stream_seed(seed, "ics"))
    ic_seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=n)]
    ics = []
    for s in ic_seeds:
        _, info = env.reset(seed=s)
        ics.append(info["ic"])
    return ic_seeds, ics


def collect_hitl(seed: int, novice_path: Path, settings: ProtocolSettings) -> HitlData:
    """The seed's five HITL episodes: the novice proposes, the scripted overseer decides."""
    torch.manual_seed(stream_seed(seed, "hitl"))
    river_seed = protocol_river_seed(seed)
    env = make_env(river_seed, settings)
    ic_seeds, ics = draw_initial_conditions(env, seed, settings.n_episodes)
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    buffer = HitlBuffer()
    table = []
    overseer_config = settings.overseer_config()
    for i in range(len(ics)):
        overseer = ScriptedOverseer(overseer_config, seed=stream_seed(seed, "overseer", i))
        steps, summary = run_hitl_episode(
            env,
            novice.net,
            overseer,
            ic_seed=ic_seeds[i],
            seed=stream_seed(seed, "hitl", i),
        )
        buffer.append_episode(steps)
        table.append(
            {
                "episode": i,
                "steps": summary.steps,
                "interventions": summary.interventions,
                "intervention_rate": summary.intervention_rate,
                "preferences": sum(s.is_preference for s in steps),
                "reward": summary.total_reward,
                "end_reason": str(summary.end_reason),
                "terminal_excluded": steps[-1].excluded,
            }
        )
    return HitlData(seed, river_seed, ic_seeds, ics, buffer, table)


def evaluate_on_ic(
    env: RiverEnv, net: RiverNet, hitl: HitlData, i: int, settings: ProtocolSettings
) -> float:
    """Mean episodic reward of ``net`` flying alone (no overseer) from the seed's IC ``i``
    over ``settings.eval_episodes`` episodes.

    The sampling seeds depend on (seed, IC, repeat) only: every method and the novice
    meet the same random numbers on the same IC.
    """
    total = 0.0
    for r in range(settings.eval_episodes):
        _, summary = run_hitl_episode(
            env,
            net,
            None,
            ic_seed=hitl.ic_seeds[i],
            seed=stream_seed(hitl.seed, "eval", i, r),
            greedy=settings.eval_greedy,
        )
        total += summary.total_reward
    return total / settings.eval_episodes


def evaluate_novice(hitl: HitlData, novice_path: Path, settings: ProtocolSettings) -> list[float]:
    """The baseline: the novice on each of the seed's ICs."""
    net = load_net(novice_path)
    env = make_env(hitl.river_seed, settings)
    return [evaluate_on_ic(env, net, hitl, i, settings) for i in range(len(hitl.ics))]


def reward_series(net: RiverNet, episode: list[HitlStep], which: str) -> list[float]:
    """R_phi(s_t, a_t) along a recorded episode, s_t from the executed history.

    ``which`` is "agent" (a^a, the proposals) or "executed" (a^e).
    """
    obs = torch.as_tensor(np.stack([s.obs for s in episode]), dtype=torch.float32)  # (T, 256)
    executed = torch.tensor([s.executed_action for s in episode], dtype=torch.long)  # (T, 4)
    prev = torch.cat([torch.tensor([NOOP], dtype=torch.long), executed[:-1]])  # (T, 4)
    if which == "agent":
        actions = torch.tensor([s.agent_action for s in episode], dtype=torch.long)
    elif which == "executed":
        actions = executed
    else:
        raise ValueError(f"which must be 'agent' or 'executed', got {which!r}")
    with torch.no_grad():
        z, _ = net.encode(obs[None], prev[None])  # (1, T, 64)
        r = net.reward(z, actions[None])[0]  # (T,)
    return [float(v) for v in r]


def reward_estimates(
    seed: int, novice: RiverNet, final: RiverNet, buffer: HitlBuffer
) -> dict[str, Any]:
    """The two reward-estimate series of the paper: episode 0 (a^a) and the last (a^e)."""
    out: dict[str, Any] = {"seed": seed}
    last = len(buffer.episodes) - 1
    for key, ep, which in (("episode0_agent", 0, "agent"), ("episode4_executed", last, "executed")):
        episode = buffer.episodes[ep]
        out[key] = {
            "episode": ep,
            "novice": reward_series(novice, episode, which),
            "spar_h_cp4": reward_series(final, episode, which),
            "intervened": [bool(s.intervened) for s in episode],
        }
    return out


# RetrainStats fields kept in results.json; ``seconds`` is wall time and would break the
# byte-identical rerun, so it goes to timing.json instead.
_STATS_FIELDS = (
    "n_steps",
    "n_interventions",
    "n_preferences",
    "kl",
    "gate_acceptance",
    "reward_pref_acc_before",
    "reward_pref_acc_after",
    "policy_pref_acc_before",
    "policy_pref_acc_after",
    "noop_reason",
    "skipped_terms",
)


def run_method(
    hitl: HitlData,
    method: str,
    novice_path: Path,
    settings: ProtocolSettings,
    retrain_config: RetrainConfig,
) -> dict[str, Any]:
    """Cp0..Cp4 of ``method`` by sequential retraining, then evaluations 1 and 2."""
    torch.manual_seed(stream_seed(hitl.seed, "method", method))
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    env = make_env(hitl.river_seed, settings)
    n = len(hitl.buffer.episodes)
    checkpoint = novice
    per_checkpoint: list[float] = []
    retrain_records: list[dict[str, Any]] = []
    seconds = 0.0
    for i in range(n):
        # Cp_i: from Cp_{i-1} (the novice for Cp0) on the cumulative buffer of episodes 0..i.
        try:
            checkpoint, stats = retrain(
                checkpoint, hitl.buffer.prefix(i + 1), method, retrain_config
            )
        except RetrainDivergedError as e:
            # As the product's validation gate would, keep the incoming weights: Cp_i is
            # Cp_{i-1}, and the report counts the failure against the method.
            retrain_records.append({"diverged": str(e)})
        else:
            checkpoint.net.eval()
            seconds += stats.seconds
            record: dict[str, Any] = {k: getattr(stats, k) for k in _STATS_FIELDS}
            record["final_loss"] = stats.loss_per_epoch[-1] if stats.loss_per_epoch else None
            record["diverged"] = None
            retrain_records.append(record)
        per_checkpoint.append(evaluate_on_ic(env, checkpoint.net, hitl, i, settings))
    # Evaluation 2 reuses evaluation 1's last entry: Cp4 on IC 4 with the same streams.
    final = [evaluate_on_ic(env, checkpoint.net, hitl, j, settings) for j in range(n - 1)]
    final.append(per_checkpoint[-1])
    out: dict[str, Any] = {
        "per_checkpoint": per_checkpoint,
        "final": final,
        "retrain": retrain_records,
        "retrain_seconds": seconds,
    }
    if method == Method.SPAR_H.value:
        out["reward_estimates"] = reward_estimates(
            hitl.seed, novice.net, checkpoint.net, hitl.buffer
        )
    return out
