"""The paper protocol's retraining runs on one seed's HITL data (steps 2-5 of
``bench.paper.protocol``): each method's checkpoint chain and its evaluations, the
sample-efficiency reruns, SPAR-H's reward estimates, the ceilings, and the points of the
update-budget sweep."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.paper.protocol import (
    HitlData,
    ProtocolSettings,
    extra_eval,
    load_net,
    make_env,
    method_config,
    truncate_after_interventions,
)
from bench.paper.seeding import stream_seed
from bench.paper.solo_flights import (
    evaluate_episodes_on_ic,
    evaluate_heldout,
    evaluate_on_ic,
    run_overseer_alone,
)
from core.actions import NOOP
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, retrain
from core.learn.behaviour_cloning import clone_overseer
from core.learn.retrain_types import RetrainDivergedError
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, load_checkpoint
from core.sim import RiverEnv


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
