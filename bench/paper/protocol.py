"""One seed of the paper's simulated protocol (section Experiments of the paper).

1. Five HITL rollouts of the novice with the scripted overseer, each from a random IC of
   the seed's river, each until termination (``collect_hitl``).
2. Per method, sequential retraining on the cumulative buffer: Cp0 from the novice on
   episode 0, Cp_i from Cp_{i-1} on episodes 0..i (``method_runs.run_method``).
3. Evaluation 1: Cp_i on IC i; evaluation 2: Cp4 on all five ICs; the novice on every IC
   is the baseline of both (``solo_flights.evaluate_novice``).
4. For SPAR-H, R_phi of the novice and of Cp4 along the recorded episodes 0 and 4, and
   along one more HITL episode on a held-out river that no reward head was fitted on.
5. Beyond the paper: Cp4 also flies five held-out ICs of a river no checkpoint saw;
   every method is rerun on the buffer cut after its first n interventions (sample
   efficiency); ceilings and floors on the same ICs (``method_runs.run_ceilings``): the scripted
   overseer alone and behaviour cloning of the overseer on every step of the same
   rollouts, GRU frozen and unfrozen.

Two overseer models decide the HITL data: ``conservative`` (the scripted overseer of
the paper's protocol) and ``attentive`` (``core.overseer.AttentiveOverseer``).

This module holds the settings, the seed's ICs and its HITL data; the retraining runs
are ``bench.paper.method_runs``'s and the evaluation flights ``bench.paper.solo_flights``'s
(``eval_episodes`` sampled episodes per (checkpoint, IC), common random numbers).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch

from bench.paper.seeding import heldout_river_seed, protocol_river_seed, stream_seed
from core.actions import Action, ActionSwitches, effective_action
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, product_default
from core.learn.product_default import spar_ha_config
from core.model import RiverNet
from core.model.checkpoint import load_checkpoint
from core.overseer import AttentiveOverseer, OverseerConfig, ScriptedOverseer
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.sim import InitialCondition, RiverConfig, RiverEnv

MistakeKind = Literal["miss", "random", "either"]
MISTAKE_KINDS: tuple[str, ...] = get_args(MistakeKind)
DEFAULT_MISTAKE_KIND: MistakeKind = OverseerConfig.mistake_kind
OverseerModel = Literal["conservative", "attentive"]
OVERSEER_MODELS: tuple[OverseerModel, ...] = get_args(OverseerModel)
PRODUCT_DEFAULT = product_default()[0].value


@dataclass(frozen=True)
class OnlineSettings:
    """The online deployment scenario (the paper's field protocol, in simulation)."""

    n_sorties: int = 5
    sortie_steps: int = 120  # battery limit per sortie
    retrain_every: int = 10
    window: int = 50  # moving-average window of the intervention rate
    # Overseer models that fly the online scenario (the conservative one is the paper's).
    overseer_models: tuple[str, ...] = ("conservative",)


@dataclass(frozen=True)
class ProtocolSettings:
    """What one seed of the protocol does; recorded in results.json."""

    preset: str = "medium"
    n_episodes: int = 5
    max_steps: int = 500  # the environment's MaxStepReached limit (HITL and evaluation)
    eval_greedy: bool = False
    # Sampled evaluation episodes per (checkpoint, IC), averaged: the paper flies one; a
    # few more make the comparison less a matter of one sampling draw (2, to fit the
    # benchmark's time budget on two shared cores).
    eval_episodes: int = 2
    online: OnlineSettings | None = field(default_factory=OnlineSettings)
    # The scripted overseer's imperfection (HITL collection and the online scenario): on
    # a needed intervention, with this probability, a mistake of this kind. 0 = the
    # scripted overseer's own near-perfect behaviour.
    overseer_mistake_rate: float = 0.0
    overseer_mistake_kind: MistakeKind = DEFAULT_MISTAKE_KIND
    overseer_models: tuple[OverseerModel, ...] = OVERSEER_MODELS
    # Methods per overseer model beyond the first, as a subset of the run's methods (the
    # first model runs them all); to fit the time budget on two shared cores.
    model_methods: tuple[tuple[str, tuple[str, ...]], ...] = (
        ("attentive", ("SPAR-H", "IWR", "HG-DAgger", "SPAR-HA")),
    )
    # Overseer models of the further seeds (only the novice and the product default fly).
    further_overseer_models: tuple[OverseerModel, ...] = ("conservative",)
    # Sample efficiency: each method again on the buffer cut after its first n
    # interventions (budgets at or above the buffer's count are the full run).
    intervention_budgets: tuple[int, ...] = (25, 50, 100, 150)
    # Sampled episodes per IC for the evaluations beyond the paper's two (held-out ICs,
    # sample efficiency, behaviour cloning): fewer than ``eval_episodes`` to fit the budget.
    extra_eval_episodes: int = 1
    # Behaviour cloning of the overseer (a ceiling, fixed a priori): full-batch Adam steps.
    bc_steps: int = 100
    bc_lr: float = 3e-3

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
        online=OnlineSettings(
            n_sorties=2,
            sortie_steps=30,
            retrain_every=10,
            window=10,
            overseer_models=("conservative", "attentive"),
        ),
        further_overseer_models=OVERSEER_MODELS,
        model_methods=(),
        intervention_budgets=(2, 4),
        bc_steps=5,
        extra_eval_episodes=1,
    )


def extra_eval(settings: ProtocolSettings) -> ProtocolSettings:
    """The settings of the evaluations beyond the paper's two (``extra_eval_episodes``)."""
    return replace(
        settings, eval_episodes=min(settings.eval_episodes, settings.extra_eval_episodes)
    )


def methods_for(model: str, methods: list[str], settings: ProtocolSettings) -> list[str]:
    """The run's methods that the overseer model ``model`` runs (in the run's order)."""
    subset = dict(settings.model_methods).get(model)
    return list(methods) if subset is None else [m for m in methods if m in subset]


def make_overseer(
    model: str, settings: ProtocolSettings, seed: int, *, record_labels: bool = False
) -> ScriptedOverseer:
    """The overseer model ``model`` with the run's mistake settings, seeded ``seed``."""
    config = settings.overseer_config()
    if model == "attentive":
        return AttentiveOverseer(config, seed=seed, record_labels=record_labels)
    if model == "conservative":
        return ScriptedOverseer(config, seed=seed, record_labels=record_labels)
    raise ValueError(f"overseer model must be one of {', '.join(OVERSEER_MODELS)}, got {model!r}")


def method_config(method: str, retrain_config: RetrainConfig) -> RetrainConfig:
    """The product default keeps its own config, SPAR-HA (the previous default) the budget
    its sweep chose; the paper's methods share the bench's."""
    if method == PRODUCT_DEFAULT:
        return product_default()[1]
    if method == Method.SPAR_HA.value:
        return spar_ha_config()
    return retrain_config


@dataclass
class HitlData:
    """The seed's shared HITL data: ICs, the buffer and the per-episode table."""

    seed: int
    river_seed: int
    ic_seeds: list[int]
    ics: list[InitialCondition]
    buffer: HitlBuffer
    table: list[dict[str, Any]]
    overseer_model: str = "conservative"
    labels: list[list[Action]] | None = None  # the overseer's best action at every step
    heldout_river_seed: int = 0
    heldout_ic_seeds: list[int] = field(default_factory=list)
    unfitted: list[HitlStep] = field(default_factory=list)  # a HITL episode on the held-out river
    # Share of the approved steps whose motion flown is the overseer's own best one
    # (None without labels): how much an anchor on approvals teaches of the overseer.
    approved_label_agreement: float | None = None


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
    env: RiverEnv, seed: int, n: int, stream: str = "ics"
) -> tuple[list[int], list[InitialCondition]]:
    """``n`` random ICs of the env's river: the reset seeds and the ICs they draw."""
    rng = np.random.default_rng(stream_seed(seed, stream))
    ic_seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=n)]
    ics = []
    for s in ic_seeds:
        _, info = env.reset(seed=s)
        ics.append(info["ic"])
    return ic_seeds, ics


def collect_hitl(
    seed: int,
    novice_path: Path,
    settings: ProtocolSettings,
    overseer_model: str = "conservative",
    record_labels: bool = True,
) -> HitlData:
    """The seed's five HITL episodes: the novice proposes, the overseer model decides.

    With ``record_labels`` the overseer's own best action is kept at every step (for
    behaviour cloning); it changes no decision and draws nothing from any stream.
    """
    torch.manual_seed(stream_seed(seed, "hitl"))
    river_seed = protocol_river_seed(seed)
    env = make_env(river_seed, settings)
    ic_seeds, ics = draw_initial_conditions(env, seed, settings.n_episodes)
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    buffer = HitlBuffer()
    table = []
    labels: list[list[Action]] = []
    for i in range(len(ics)):
        overseer = make_overseer(
            overseer_model,
            settings,
            stream_seed(seed, "overseer", i),
            record_labels=record_labels,
        )
        rig = sim_rig(env, ScriptedDecider(overseer, env), ic_seed=ic_seeds[i])
        summary = fly_episode(rig, novice.net, seed=stream_seed(seed, "hitl", i))
        steps = list(summary.history)
        buffer.append_episode(steps)
        if overseer.labels is not None:
            labels.append(list(overseer.labels))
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
    heldout = heldout_river_seed(seed)
    env_h = make_env(heldout, settings)
    heldout_ic_seeds, _ = draw_initial_conditions(env_h, seed, settings.n_episodes, "heldout-ics")
    overseer = make_overseer(overseer_model, settings, stream_seed(seed, "unfitted-overseer"))
    rig = sim_rig(env_h, ScriptedDecider(overseer, env_h), ic_seed=heldout_ic_seeds[0])
    unfitted = list(fly_episode(rig, novice.net, seed=stream_seed(seed, "unfitted")).history)
    return HitlData(
        seed,
        river_seed,
        ic_seeds,
        ics,
        buffer,
        table,
        overseer_model=overseer_model,
        labels=labels if record_labels else None,
        heldout_river_seed=heldout,
        heldout_ic_seeds=heldout_ic_seeds,
        unfitted=unfitted,
        approved_label_agreement=(
            approved_label_agreement(buffer, labels, env.config.switches) if record_labels else None
        ),
    )


def approved_label_agreement(
    buffer: HitlBuffer, labels: Sequence[Sequence[Action]], switches: ActionSwitches
) -> float | None:
    """Share of the approved, non-excluded steps on which the motion flown is the motion
    the overseer would have chosen (None when no step was approved).

    Both sides go through ``effective_action`` under the env's switches: under
    ``first_branch_wins`` a 4-branch proposal and a one-branch label that fly the same
    motion differ as raw actions, and what an anchor on approvals teaches is the motion.
    """
    approved = same = 0
    for episode, wanted in zip(buffer.episodes, labels, strict=True):
        if len(episode) != len(wanted):
            raise ValueError(f"{len(wanted)} labels for an episode of {len(episode)} steps")
        for step, label in zip(episode, wanted, strict=True):
            if step.intervened or step.demonstrated or step.excluded:
                continue
            approved += 1
            flown = effective_action(step.executed_action, switches)
            same += flown == effective_action(label, switches)
    return same / approved if approved else None


def truncate_after(buffer: HitlBuffer, n: int, counts: Callable[[HitlStep], bool]) -> HitlBuffer:
    """The buffer as it stood right after its ``n``-th step that ``counts`` (included)."""
    out = HitlBuffer()
    seen = 0
    for episode in buffer.episodes:
        kept: list[HitlStep] = []
        for step in episode:
            kept.append(step)
            seen += counts(step)
            if seen >= n:
                out.append_episode(kept)
                return out
        out.append_episode(kept)
    return out


def truncate_after_interventions(buffer: HitlBuffer, n: int) -> HitlBuffer:
    """The buffer as it stood right after its ``n``-th intervention (the step included)."""
    return truncate_after(buffer, n, lambda step: step.intervened)
