"""The evaluations: controllers flown on a list of ``EpisodeSpec`` (river seed, IC seed).

``evaluate_policy`` (the policy alone, or under the scripted overseer), ``evaluate_random``
and ``evaluate_overseer_alone`` each fly every spec with ``core.runner.fly_episode`` on a
``sim_rig`` (the one step loop, ground-truth segmentation) and report episodic reward and
coverage; the novice's manifest, the validation gate and the benchmarks use them. The
random controller and the overseer alone are pilots (``core.runner.pilots``): deciders
that fly every step in a stand-in network's place.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.learn.seeds import EpisodeSpec
from core.model import RiverNet
from core.overseer.scripted import OverseerConfig, ScriptedOverseer
from core.runner import Episode, ScriptedDecider, Unreviewed, fly_episode, sim_rig
from core.runner.pilots import overseer_alone, stand_in_policy, uniform_random_pilot
from core.sim import RiverConfig, RiverEnv

EnvFactory = Callable[[int], RiverEnv]


class RolloutError(ValueError):
    """An evaluation that cannot be flown (no spec, or a spec that is not an EpisodeSpec)."""


@dataclass(frozen=True)
class EvalResult:
    """Episodes of one controller over a list of specs, with their means."""

    name: str
    episodes: tuple[Episode, ...] = field(default_factory=tuple)

    @property
    def rewards(self) -> np.ndarray:
        """Episodic reward per episode."""
        return np.array([e.total_reward for e in self.episodes], dtype=np.float64)

    @property
    def coverages(self) -> np.ndarray:
        """Coverage fraction per episode."""
        return np.array([e.coverage for e in self.episodes], dtype=np.float64)

    @property
    def mean_reward(self) -> float:
        """Mean episodic reward."""
        return float(self.rewards.mean()) if self.episodes else math.nan

    @property
    def mean_coverage(self) -> float:
        """Mean fraction of the river covered."""
        return float(self.coverages.mean()) if self.episodes else math.nan

    @property
    def intervention_rate(self) -> float:
        """Interventions over all steps of all episodes (0 without an overseer)."""
        steps = sum(e.steps for e in self.episodes)
        return sum(e.interventions for e in self.episodes) / steps if steps else 0.0

    @property
    def mean_steps(self) -> float:
        """Mean episode length."""
        return float(np.mean([e.steps for e in self.episodes])) if self.episodes else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record: means, standard deviations, end reasons and episodes."""
        reasons: dict[str, int] = {}
        for e in self.episodes:
            reasons[str(e.end_reason)] = reasons.get(str(e.end_reason), 0) + 1
        return {
            "name": self.name,
            "n_episodes": len(self.episodes),
            "mean_reward": self.mean_reward,
            "std_reward": float(self.rewards.std()) if self.episodes else math.nan,
            "mean_coverage": self.mean_coverage,
            "std_coverage": float(self.coverages.std()) if self.episodes else math.nan,
            "mean_steps": self.mean_steps,
            "intervention_rate": self.intervention_rate,
            "end_reasons": dict(sorted(reasons.items())),
            "episodes": [e.to_dict() for e in self.episodes],
        }


def make_env_factory(preset: str = "medium", **overrides: Any) -> EnvFactory:
    """A factory ``river_seed -> RiverEnv`` that builds each river once and reuses it."""
    cache: dict[int, RiverEnv] = {}

    def factory(river_seed: int) -> RiverEnv:
        if river_seed not in cache:
            cache[river_seed] = RiverEnv(
                RiverConfig(preset=preset, river_seed=river_seed), **overrides
            )
        return cache[river_seed]

    return factory


def _check_specs(specs: Sequence[EpisodeSpec]) -> None:
    if not specs:
        raise RolloutError("an evaluation needs at least one episode spec")
    for s in specs:
        if not isinstance(s, EpisodeSpec):
            raise RolloutError(f"specs must be EpisodeSpec, got {s!r}")


def evaluate_policy(
    env_factory: EnvFactory,
    net: RiverNet,
    specs: Sequence[EpisodeSpec],
    *,
    greedy: bool = True,
    seed: int = 0,
    overseer: ScriptedOverseer | None = None,
    name: str = "policy",
) -> EvalResult:
    """Fly ``net`` (optionally with ``overseer`` deciding) on every spec.

    Episode ``i`` samples with seed ``seed + i``, so results do not depend on the order
    in which other evaluations ran.
    """
    _check_specs(specs)
    out = []
    for i, spec in enumerate(specs):
        env = env_factory(spec.river_seed)
        decider = ScriptedDecider(overseer, env) if overseer is not None else Unreviewed()
        rig = sim_rig(env, decider, ic_seed=spec.ic_seed)
        out.append(fly_episode(rig, net, greedy=greedy, seed=seed + i).without_record())
    return EvalResult(name, tuple(out))


def evaluate_random(
    env_factory: EnvFactory, specs: Sequence[EpisodeSpec], *, seed: int = 0
) -> EvalResult:
    """Uniformly random actions over the 81 joint actions (episode ``i`` seeded ``seed + i``)."""
    _check_specs(specs)
    out = []
    for i, spec in enumerate(specs):
        pilot = uniform_random_pilot(np.random.default_rng(seed + i))
        rig = sim_rig(env_factory(spec.river_seed), pilot, ic_seed=spec.ic_seed)
        out.append(fly_episode(rig, stand_in_policy()).without_record())
    return EvalResult("random", tuple(out))


def evaluate_overseer_alone(
    env_factory: EnvFactory,
    specs: Sequence[EpisodeSpec],
    *,
    config: OverseerConfig | None = None,
    seed: int = 0,
) -> EvalResult:
    """The scripted overseer flying alone: its search's best action at every step."""
    _check_specs(specs)
    pilot = overseer_alone(ScriptedOverseer(config, seed=seed))
    out = []
    for spec in specs:
        rig = sim_rig(env_factory(spec.river_seed), pilot, ic_seed=spec.ic_seed)
        out.append(fly_episode(rig, stand_in_policy()).without_record())
    return EvalResult("overseer-alone", tuple(out))
