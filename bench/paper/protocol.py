"""One seed of the paper's simulated protocol (section Experiments of the paper).

1. Five HITL rollouts of the novice with the scripted overseer, each from a random IC of
   the seed's river, each until termination (``collect_hitl``).
2. Per method, sequential retraining on the cumulative buffer: Cp0 from the novice on
   episode 0, Cp_i from Cp_{i-1} on episodes 0..i (``run_method``).
3. Evaluation 1: Cp_i on IC i; evaluation 2: Cp4 on all five ICs; the novice on every IC
   is the baseline of both (``evaluate_novice``).
4. For SPAR-H, R_phi of the novice and of Cp4 along the recorded episodes 0 and 4, and
   along one more HITL episode on a held-out river that no reward head was fitted on.
5. Beyond the paper: Cp4 also flies five held-out ICs of a river no checkpoint saw;
   every method is rerun on the buffer cut after its first n interventions (sample
   efficiency); ceilings and floors on the same ICs (``run_ceilings``): the scripted
   overseer alone and behaviour cloning of the overseer on every step of the same
   rollouts, GRU frozen and unfrozen.

Two overseer models decide the HITL data: ``conservative`` (the scripted overseer of
the paper's protocol) and ``attentive`` (``core.overseer.AttentiveOverseer``).

Evaluation flies the plain policy, no overseer, ``eval_episodes`` sampled episodes per
(checkpoint, IC). Policy sampling is seeded per (seed, IC, repeat), identical for every
method and the novice (common random numbers), so two checkpoints that propose the same
actions fly the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch

from bench.paper.seeding import heldout_river_seed, protocol_river_seed, stream_seed
from core.actions import NOOP, Action, ActionSwitches, effective_action
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, product_default, retrain
from core.learn.behaviour_cloning import clone_overseer
from core.learn.product_default import spar_ha_config
from core.learn.retrain_types import RetrainDivergedError
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, load_checkpoint
from core.overseer import AttentiveOverseer, OverseerConfig, ScriptedOverseer
from core.runner import ScriptedDecider, Unreviewed, fly_episode, sim_rig
from core.runner.pilots import overseer_alone, stand_in_policy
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


def _alone_rewards(
    env: RiverEnv, net: RiverNet, ic_seed: int, seeds: Sequence[int], greedy: bool
) -> list[float]:
    """Episodic rewards of ``net`` flying alone from ``ic_seed``, one episode per seed."""
    out = []
    for seed in seeds:
        rig = sim_rig(env, Unreviewed(), ic_seed=ic_seed)
        out.append(fly_episode(rig, net, seed=seed, greedy=greedy).total_reward)
    return out


def evaluate_episodes_on_ic(
    env: RiverEnv, net: RiverNet, hitl: HitlData, i: int, settings: ProtocolSettings
) -> list[float]:
    """Episodic rewards of ``net`` flying alone (no overseer) from the seed's IC ``i``, one
    per each of ``settings.eval_episodes`` episodes, in stream order.

    The sampling seeds depend on (seed, IC, repeat) only: every method and the novice
    meet the same random numbers on the same IC, and the first k episodes of a longer
    evaluation are the evaluation at k (so it can sit beside one flown with k).
    """
    seeds = [stream_seed(hitl.seed, "eval", i, r) for r in range(settings.eval_episodes)]
    return _alone_rewards(env, net, hitl.ic_seeds[i], seeds, settings.eval_greedy)


def evaluate_on_ic(
    env: RiverEnv, net: RiverNet, hitl: HitlData, i: int, settings: ProtocolSettings
) -> float:
    """Mean episodic reward of ``net`` alone from IC ``i`` (``evaluate_episodes_on_ic``)."""
    return float(np.mean(evaluate_episodes_on_ic(env, net, hitl, i, settings)))


def evaluate_heldout_episodes(
    net: RiverNet, hitl: HitlData, settings: ProtocolSettings
) -> list[list[float]]:
    """Episodic rewards of ``net`` alone on each held-out IC (a river no one trained on),
    ``settings.eval_episodes`` per IC in stream order.

    Sampling streams depend on (seed, held-out IC, repeat) only, as in ``evaluate_on_ic``.
    """
    env = make_env(hitl.heldout_river_seed, settings)
    return [
        _alone_rewards(
            env,
            net,
            ic_seed,
            [stream_seed(hitl.seed, "heldout-eval", i, r) for r in range(settings.eval_episodes)],
            settings.eval_greedy,
        )
        for i, ic_seed in enumerate(hitl.heldout_ic_seeds)
    ]


def evaluate_heldout(net: RiverNet, hitl: HitlData, settings: ProtocolSettings) -> list[float]:
    """Mean episodic reward of ``net`` alone on each held-out IC
    (``evaluate_heldout_episodes``)."""
    return [float(np.mean(r)) for r in evaluate_heldout_episodes(net, hitl, settings)]


def evaluate_novice(
    hitl: HitlData, novice_path: Path, settings: ProtocolSettings
) -> dict[str, Any]:
    """The baseline: the novice on each of the seed's ICs (the mean, and every episode)
    and on the held-out ICs."""
    net = load_net(novice_path)
    env = make_env(hitl.river_seed, settings)
    episodes = [evaluate_episodes_on_ic(env, net, hitl, i, settings) for i in range(len(hitl.ics))]
    return {
        "ics": [float(np.mean(e)) for e in episodes],
        "ics_episodes": episodes,
        "heldout": evaluate_heldout(net, hitl, extra_eval(settings)),
    }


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
    seed: int,
    novice: RiverNet,
    final: RiverNet,
    buffer: HitlBuffer,
    unfitted: list[HitlStep] | None = None,
) -> dict[str, Any]:
    """The two reward-estimate series of the paper: episode 0 (a^a) and the last (a^e);
    with ``unfitted``, the same two series along an episode no reward head was fitted on."""
    out: dict[str, Any] = {"seed": seed}
    last = len(buffer.episodes) - 1
    series: list[tuple[str, list[HitlStep], int, str]] = [
        ("episode0_agent", buffer.episodes[0], 0, "agent"),
        ("episode4_executed", buffer.episodes[last], last, "executed"),
    ]
    if unfitted:
        series += [
            ("unfitted_agent", unfitted, -1, "agent"),
            ("unfitted_executed", unfitted, -1, "executed"),
        ]
    for key, episode, ep, which in series:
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
    "holdout_steps",
    "kept_epoch",
)


def retrain_chain(
    novice: Checkpoint,
    buffer: HitlBuffer,
    method: str,
    config: RetrainConfig,
    on_checkpoint: Callable[[int, Checkpoint], None] | None = None,
) -> tuple[Checkpoint, list[dict[str, Any]], float]:
    """Cp0..Cp_{n-1} by sequential retraining on the cumulative prefixes of ``buffer``.

    ``on_checkpoint(i, checkpoint)`` (optional) sees each Cp_i. A diverged retrain keeps
    the incoming weights, as the product's validation gate would.
    """
    checkpoint = novice
    records: list[dict[str, Any]] = []
    seconds = 0.0
    for i in range(len(buffer.episodes)):
        try:
            checkpoint, stats = retrain(checkpoint, buffer.prefix(i + 1), method, config)
        except RetrainDivergedError as e:
            records.append({"diverged": str(e)})
        else:
            checkpoint.net.eval()
            seconds += stats.seconds
            record: dict[str, Any] = {k: getattr(stats, k) for k in _STATS_FIELDS}
            record["final_loss"] = stats.loss_per_epoch[-1] if stats.loss_per_epoch else None
            record["diverged"] = None
            records.append(record)
        if on_checkpoint is not None:
            on_checkpoint(i, checkpoint)
    return checkpoint, records, seconds


def run_method(
    hitl: HitlData,
    method: str,
    novice_path: Path,
    settings: ProtocolSettings,
    retrain_config: RetrainConfig,
    cuts: bool = True,
) -> dict[str, Any]:
    """Cp0..Cp4 of ``method`` by sequential retraining, evaluations 1 and 2 (every episode
    of evaluation 2 kept in ``final_episodes``), the held-out ICs, and with ``cuts`` the
    sample-efficiency reruns on the buffer cut after n interventions."""
    torch.manual_seed(stream_seed(hitl.seed, "method", method))
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    env = make_env(hitl.river_seed, settings)
    config = method_config(method, retrain_config)
    per_checkpoint: list[list[float]] = []

    def evaluate_1(i: int, checkpoint: Checkpoint) -> None:
        per_checkpoint.append(evaluate_episodes_on_ic(env, checkpoint.net, hitl, i, settings))

    checkpoint, records, seconds = retrain_chain(novice, hitl.buffer, method, config, evaluate_1)
    n = len(hitl.buffer.episodes)
    # Evaluation 2 reuses evaluation 1's last entry: Cp4 on IC 4 with the same streams.
    final = [evaluate_episodes_on_ic(env, checkpoint.net, hitl, j, settings) for j in range(n - 1)]
    final.append(per_checkpoint[-1])
    out: dict[str, Any] = {
        "per_checkpoint": [float(np.mean(e)) for e in per_checkpoint],
        "final": [float(np.mean(e)) for e in final],
        "final_episodes": final,
        "heldout": evaluate_heldout(checkpoint.net, hitl, extra_eval(settings)),
        "retrain": records,
        "retrain_seconds": seconds,
    }
    if cuts:
        out["sample_efficiency"] = sample_efficiency(hitl, method, novice, env, settings, config)
    if method == Method.SPAR_H.value:
        out["reward_estimates"] = reward_estimates(
            hitl.seed, novice.net, checkpoint.net, hitl.buffer, hitl.unfitted
        )
    return out


def sample_efficiency(
    hitl: HitlData,
    method: str,
    novice: Checkpoint,
    env: RiverEnv,
    settings: ProtocolSettings,
    config: RetrainConfig,
) -> dict[str, Any]:
    """Cp of the buffer cut after its first n interventions, on all five ICs, per budget n
    below the buffer's count (the full buffer is the main run's Cp4), each IC flown with
    ``episodes`` (= ``extra_eval_episodes``) sampled episodes."""
    total = hitl.buffer.n_interventions
    extra = extra_eval(settings)
    rewards: dict[str, list[float]] = {}
    for budget in settings.intervention_budgets:
        if budget >= total:
            continue
        cut = truncate_after_interventions(hitl.buffer, budget)
        checkpoint, _, _ = retrain_chain(novice, cut, method, config)
        rewards[str(budget)] = [
            evaluate_on_ic(env, checkpoint.net, hitl, j, extra) for j in range(len(hitl.ics))
        ]
    return {"episodes": extra.eval_episodes, "rewards": rewards}


def run_overseer_alone(hitl: HitlData, settings: ProtocolSettings) -> dict[str, Any]:
    """The ceiling of the overseer flying alone (its search's best action at every step)
    on the seed's ICs and held-out ICs. Every overseer model shares this search, so one
    run per seed serves them all; it is deterministic, one episode per IC."""
    env = make_env(hitl.river_seed, settings)
    env_h = make_env(hitl.heldout_river_seed, settings)
    overseer = ScriptedOverseer(settings.overseer_config(), seed=stream_seed(hitl.seed, "alone"))
    pilot = overseer_alone(overseer)

    def reward(env: RiverEnv, ic_seed: int) -> float:
        return fly_episode(sim_rig(env, pilot, ic_seed=ic_seed), stand_in_policy()).total_reward

    return {
        "final": [reward(env, s) for s in hitl.ic_seeds],
        "heldout": [reward(env_h, s) for s in hitl.heldout_ic_seeds],
    }


def run_ceilings(
    hitl: HitlData,
    novice_path: Path,
    settings: ProtocolSettings,
    overseer_alone: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Ceilings on the same ICs: the overseer flying alone (``overseer_alone`` if already
    flown for this seed); behaviour cloning of the overseer on every step of the same
    rollouts, GRU frozen and (ablation) unfrozen; and, GRU frozen, on as many random
    labelled steps as each sample-efficiency budget has interventions."""
    if hitl.labels is None:
        raise ValueError("run_ceilings needs HITL data collected with record_labels=True")
    torch.manual_seed(stream_seed(hitl.seed, "ceilings"))
    env = make_env(hitl.river_seed, settings)
    out: dict[str, Any] = {"overseer_alone": overseer_alone or run_overseer_alone(hitl, settings)}
    novice = load_net(novice_path)
    labels = hitl.labels
    extra = extra_eval(settings)
    # The BC evaluations' episodes per IC (the overseer alone is deterministic: any count).
    out["episodes"] = extra.eval_episodes

    def clone(**how: Any) -> tuple[RiverNet, float]:
        return clone_overseer(
            novice, hitl.buffer, labels, steps=settings.bc_steps, lr=settings.bc_lr, **how
        )

    def on_ics(net: RiverNet) -> list[float]:
        return [evaluate_on_ic(env, net, hitl, j, extra) for j in range(len(hitl.ics))]

    for key, freeze in (("bc_frozen", True), ("bc_unfrozen", False)):
        net, loss = clone(freeze_encoder=freeze)
        out[key] = {
            "final": on_ics(net),
            "heldout": evaluate_heldout(net, hitl, extra),
            "final_loss": loss,
            "labels": sum(len(e) for e in labels),
        }
    # As many labels as the sample-efficiency budgets' interventions, on random steps.
    gen = torch.Generator().manual_seed(stream_seed(hitl.seed, "bc_budget"))
    out["bc_frozen_budget"] = {
        str(budget): on_ics(clone(label_budget=budget, generator=gen)[0])
        for budget in settings.intervention_budgets
    }
    return out


def run_sweep_point(
    hitl: HitlData,
    method: str,
    novice_path: Path,
    settings: ProtocolSettings,
    config: RetrainConfig,
) -> dict[str, Any]:
    """One point of the update-budget sweep: Cp4 of ``method`` under ``config`` on the five
    ICs, with the last retrain's policy preference accuracy and KL."""
    torch.manual_seed(stream_seed(hitl.seed, "sweep", method))
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    env = make_env(hitl.river_seed, settings)
    checkpoint, records, _ = retrain_chain(novice, hitl.buffer, method, config)
    last = records[-1]
    return {
        "final": [
            evaluate_on_ic(env, checkpoint.net, hitl, j, settings) for j in range(len(hitl.ics))
        ],
        "policy_pref_acc": last.get("policy_pref_acc_after"),
        "kl": last.get("kl"),
        "diverged": sum(r.get("diverged") is not None for r in records),
    }
