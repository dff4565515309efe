"""Flying episodes on the simulator: HITL rollouts and the evaluations built on them.

``run_hitl_episode`` is the paper's data protocol (Experiments): the policy proposes
a^a ~ pi(.|s), the overseer approves or overrides, the executed action a^e is stepped
and fed back to the GRU as the previous action, and every step lands in a ``HitlStep``.
The terminal transition of an unhandled safety violation (the overseer did not
intervene on it) is kept for the record but marked ``excluded``, as the paper leaves it
out of retraining.

``evaluate_policy``, ``evaluate_random`` and ``evaluate_overseer_alone`` fly a list of
``EpisodeSpec`` (river seed, IC seed) and report episodic reward and coverage; the
novice's manifest and the benchmarks use them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from core.actions import NOOP, Action, all_actions
from core.buffer import HitlStep
from core.end_reasons import EndReason
from core.learn.seeds import EpisodeSpec
from core.model import RiverNet
from core.overseer.scripted import OverseerConfig, OverseerDecision, ScriptedOverseer
from core.sim import InitialCondition, RiverConfig, RiverEnv

if TYPE_CHECKING:
    from core.runner import Execution, Frame, LoopObserver, LoopStep, SimVehicle

EnvFactory = Callable[[int], RiverEnv]


class RolloutError(ValueError):
    """A rollout request that cannot be flown (bad IC choice, empty spec list, ...)."""


class EpisodeObserver(Protocol):
    """Watches a HITL episode as it is flown (to draw it, say); must not change the env.

    ``on_reset`` sees the first observation, ``on_step`` every decided step right after
    the env stepped it, with the overseer's decision (None without an overseer).
    """

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """The episode has started at ``obs``."""

    def on_step(
        self, step: HitlStep, decision: OverseerDecision | None, info: dict[str, Any]
    ) -> None:
        """``step`` was executed; ``info`` is what the env returned for it."""


@dataclass(frozen=True)
class EpisodeSummary:
    """Totals of one flown episode."""

    river_seed: int
    ic_seed: int | None
    steps: int
    total_reward: float
    segments_covered: int
    n_segments: int
    coverage: float  # fraction of the river's segments entered during the episode
    interventions: int
    end_reason: EndReason

    @property
    def intervention_rate(self) -> float:
        """Fraction of steps the overseer overrode."""
        return self.interventions / self.steps if self.steps else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {
            "river_seed": self.river_seed,
            "ic_seed": self.ic_seed,
            "steps": self.steps,
            "total_reward": self.total_reward,
            "segments_covered": self.segments_covered,
            "n_segments": self.n_segments,
            "coverage": self.coverage,
            "interventions": self.interventions,
            "intervention_rate": self.intervention_rate,
            "end_reason": str(self.end_reason),
        }


@dataclass(frozen=True)
class EvalResult:
    """Episodes of one controller over a list of specs, with their means."""

    name: str
    episodes: tuple[EpisodeSummary, ...] = field(default_factory=tuple)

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


def reset_env(
    env: RiverEnv,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
    *,
    reset_seed: int | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Reset to a seeded random IC or to a given one (exactly one of the two).

    ``reset_seed`` (only with ``ic``) seeds that reset, i.e. the env's own streams such as
    perception noise; ``ic_seed`` already seeds the reset of a random IC.
    """
    if (ic_seed is None) == (ic is None):
        raise RolloutError("give exactly one of ic_seed (a random IC) or ic (a given IC)")
    if ic is not None:
        return env.reset(seed=reset_seed, options={"ic": ic})
    if reset_seed is not None:
        raise RolloutError("reset_seed goes with ic; ic_seed already seeds the reset")
    return env.reset(seed=ic_seed)


def run_hitl_episode(
    env: RiverEnv,
    net: RiverNet,
    overseer: ScriptedOverseer | None,
    *,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
    seed: int = 0,
    greedy: bool = False,
    observer: EpisodeObserver | None = None,
    reset_seed: int | None = None,
) -> tuple[list[HitlStep], EpisodeSummary]:
    """Fly one episode with the policy proposing and ``overseer`` deciding (None: no one).

    Flown by the one step loop (``core.runner``) with the simulator as vehicle and its
    ground-truth segmentation. ``seed`` seeds the policy's sampling; the overseer draws
    from its own generator. ``observer`` (optional) is told of the reset and of every
    step, e.g. to render them. ``on_step`` runs before the next proposal, so an observer
    that updates ``net``'s parameters in place (``load_state_dict``) has the new weights
    propose from the next step on, with the GRU state carried over. ``reset_seed`` (only
    with ``ic``) seeds the reset of a given IC (the env's own streams, e.g. noise).
    """
    from core.runner import (
        GroundTruthSegmenter,
        PolicySlot,
        ScriptedDecider,
        SimVehicle,
        StepLoop,
        Unreviewed,
    )

    vehicle = SimVehicle(env)
    frame = vehicle.start(ic_seed=ic_seed, ic=ic, reset_seed=reset_seed)
    loop = StepLoop(
        frames=vehicle,
        segmenter=GroundTruthSegmenter(),
        policy=PolicySlot(net),
        decider=ScriptedDecider(overseer, env) if overseer is not None else Unreviewed(),
        vehicle=vehicle,
        observers=[_episode_observer_adapter(observer, vehicle)] if observer is not None else [],
        greedy=greedy,
        seed=seed,
    )
    loop.start(frame)
    steps = loop.run()
    return steps, _summary(env, vehicle.info, steps, ic_seed)


def _episode_observer_adapter(observer: EpisodeObserver, vehicle: SimVehicle) -> LoopObserver:
    """An ``EpisodeObserver`` (obs, overseer decision, env info) watching the loop."""
    from core.runner import LoopObserver

    class Adapter(LoopObserver):
        def on_start(self, frame: Frame, obs: object) -> None:
            observer.on_reset(vehicle.env.current_observation(), vehicle.info)

        def on_step(self, step: LoopStep, execution: Execution) -> None:
            detail = step.decision.detail
            decision = detail if isinstance(detail, OverseerDecision) else None
            observer.on_step(step.hitl, decision, execution.info)

    return Adapter()


def _summary(
    env: RiverEnv, info: dict[str, Any], steps: Sequence[HitlStep], ic_seed: int | None
) -> EpisodeSummary:
    reason = info["end_reason"]
    assert isinstance(reason, EndReason)
    return EpisodeSummary(
        river_seed=env.config.river_seed,
        ic_seed=ic_seed,
        steps=len(steps),
        total_reward=float(sum(s.true_reward or 0.0 for s in steps)),
        segments_covered=int(info["segments_covered"]),
        n_segments=int(info["n_segments"]),
        coverage=float(info["coverage"]),
        interventions=sum(s.intervened for s in steps),
        end_reason=reason,
    )


def fly_episode(
    env: RiverEnv,
    choose: Callable[[RiverEnv, np.ndarray, Action], Action],
    *,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
) -> EpisodeSummary:
    """Fly one episode where ``choose(env, obs, prev_executed)`` picks every action."""
    obs, info = reset_env(env, ic_seed, ic)
    prev: Action = NOOP
    n, total = 0, 0.0
    while True:
        action = choose(env, obs, prev)
        obs, reward, terminated, truncated, info = env.step(action)
        n += 1
        total += float(reward)
        prev = action
        if terminated or truncated:
            break
    reason = info["end_reason"]
    assert isinstance(reason, EndReason)
    return EpisodeSummary(
        river_seed=env.config.river_seed,
        ic_seed=ic_seed,
        steps=n,
        total_reward=total,
        segments_covered=int(info["segments_covered"]),
        n_segments=int(info["n_segments"]),
        coverage=float(info["coverage"]),
        interventions=0,
        end_reason=reason,
    )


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
        _, summary = run_hitl_episode(
            env, net, overseer, ic_seed=spec.ic_seed, seed=seed + i, greedy=greedy
        )
        out.append(summary)
    return EvalResult(name, tuple(out))


def evaluate_random(
    env_factory: EnvFactory, specs: Sequence[EpisodeSpec], *, seed: int = 0
) -> EvalResult:
    """Uniformly random proposals over the 81 actions (episode ``i`` seeded ``seed + i``)."""
    _check_specs(specs)
    actions = all_actions()
    out = []
    for i, spec in enumerate(specs):
        choose = _uniform_chooser(actions, np.random.default_rng(seed + i))
        out.append(fly_episode(env_factory(spec.river_seed), choose, ic_seed=spec.ic_seed))
    return EvalResult("random", tuple(out))


def _uniform_chooser(
    actions: Sequence[Action], rng: np.random.Generator
) -> Callable[[RiverEnv, np.ndarray, Action], Action]:
    def choose(_env: RiverEnv, _obs: np.ndarray, _prev: Action) -> Action:
        return actions[int(rng.integers(len(actions)))]

    return choose


def evaluate_overseer_alone(
    env_factory: EnvFactory,
    specs: Sequence[EpisodeSpec],
    *,
    config: OverseerConfig | None = None,
    seed: int = 0,
) -> EvalResult:
    """The scripted overseer flying alone: its search's best action at every step."""
    _check_specs(specs)
    overseer = ScriptedOverseer(config, seed=seed)

    def choose(env: RiverEnv, _obs: np.ndarray, _prev: Action) -> Action:
        return overseer.best_action(env)

    out = [
        fly_episode(env_factory(spec.river_seed), choose, ic_seed=spec.ic_seed) for spec in specs
    ]
    return EvalResult("overseer-alone", tuple(out))
