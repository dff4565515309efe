"""The product protocol: HITL with queries at equal label budgets (issue 19).

Beside the paper's literal protocol (interventions only, a fixed five-episode buffer),
the product asks its overseer for labels on ordinary steps. One *arm* is a query rule
("off" = interventions only, Q1, Q2, Q3) flown with a learner (the product default,
SPAR-Q, unless told otherwise) on one seed:

1. Episode i flies from the seed's training IC ``i mod 5`` (the paper protocol's ICs),
   proposed by the *policy of the moment* (the novice, then the checkpoint retrained
   after every episode, as a deployment would), decided by the scripted overseer model
   with its per-episode stream (episode i of the "off" arm is the paper protocol's HITL
   episode i), and asked through a ``QueryPlanner`` with the arm's rule, the label
   budget left and the gap. The simulated overseer answers a query with its best motion
   (``ScriptedDecider.demonstrate`` via ``QueryingDecider``).
2. After each episode the learner retrains the previous checkpoint on the cumulative
   buffer. Episodes stop when the largest budget is reached or after ``max_episodes``.
3. Nested budgets in one run: the checkpoint *at* budget n is the previous episode
   boundary's checkpoint retrained on the buffer cut right after its n-th label (the step
   included), so it holds exactly n labels (overshoot within the episode is cut off); a
   run that ends below n reports its last checkpoint with the labels it has
   (``labels`` per budget says how many).
4. Each budget's checkpoint flies the seed's five training ICs and five held-out ICs
   (``ProductSettings.eval_episodes`` each, the same seeded streams as the novice's), and
   the novice flies them with the same episode count, so every difference is paired.

Ceilings on the same ICs (``run_product_ceilings``): behaviour cloning of the overseer on
n uniformly random labelled steps of the seed's interventions-only HITL data, for every
budget n, with nested draws (one permutation per draw, its first n steps) and
``bc_draws`` draws per seed. The novice and the overseer alone come from the paper
protocol's run on the same ICs.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from bench.paper.protocol import (
    HitlData,
    ProtocolSettings,
    draw_initial_conditions,
    load_net,
    make_env,
    make_overseer,
    truncate_after,
)
from bench.paper.seeding import heldout_river_seed, protocol_river_seed, stream_seed
from bench.paper.solo_flights import EndTally, evaluate_heldout, evaluate_on_ic
from core.actions import ActionSwitches, describe_action, effective_action
from core.buffer import HitlBuffer, HitlStep
from core.learn import RetrainConfig, product_default, retrain
from core.learn.behaviour_cloning import clone_overseer
from core.learn.retrain_types import RetrainDivergedError
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, load_checkpoint
from core.queries import QueryPlanner, QuerySettings
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.runner.querying import with_queries
from core.sim import RiverEnv

PRODUCT_RULES: tuple[str, ...] = ("off", "Q1", "Q2", "Q3")


@dataclass(frozen=True)
class ProductSettings:
    """What the product protocol flies; recorded in results.json."""

    label_budgets: tuple[int, ...] = (25, 50, 100, 150)
    rules: tuple[str, ...] = PRODUCT_RULES
    min_gap: int = 5
    max_episodes: int = 8  # the most HITL episodes an arm flies to reach its largest budget
    bc_draws: int = 3  # draws per seed of the random-label BC ceiling (nested budgets)
    overseer_model: str = "conservative"
    # Sampled evaluation episodes per (checkpoint, IC), every arm, ceiling and the novice
    # alike: the choice of ``bench.paper.eval_noise`` on the reserved seeds (its record,
    # ``eval_noise.json``, says how much one sampled episode per IC widens the intervals).
    eval_episodes: int = 5

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {
            "label_budgets": list(self.label_budgets),
            "rules": list(self.rules),
            "min_gap": self.min_gap,
            "max_episodes": self.max_episodes,
            "bc_draws": self.bc_draws,
            "overseer_model": self.overseer_model,
            "eval_episodes": self.eval_episodes,
        }

    def evaluation(self, settings: ProtocolSettings) -> ProtocolSettings:
        """``settings`` with this protocol's evaluation episode count."""
        return replace(settings, eval_episodes=self.eval_episodes)


def quick_product_settings() -> ProductSettings:
    """A genuinely short product protocol for smoke tests (every path, tiny budgets)."""
    return ProductSettings(
        label_budgets=(3, 6), min_gap=2, max_episodes=3, bc_draws=3, eval_episodes=1
    )


def product_frame(seed: int, settings: ProtocolSettings, overseer_model: str) -> HitlData:
    """The seed's ICs (training and held-out) as the paper protocol draws them, without
    flying its HITL episodes: what an arm needs when it collects its own data."""
    river = protocol_river_seed(seed)
    ic_seeds, ics = draw_initial_conditions(make_env(river, settings), seed, settings.n_episodes)
    heldout = heldout_river_seed(seed)
    env_h = make_env(heldout, settings)
    heldout_ic_seeds, _ = draw_initial_conditions(env_h, seed, settings.n_episodes, "heldout-ics")
    return HitlData(
        seed,
        river,
        ic_seeds,
        ics,
        HitlBuffer(),
        [],
        overseer_model=overseer_model,
        heldout_river_seed=heldout,
        heldout_ic_seeds=heldout_ic_seeds,
    )


def cut_after_labels(buffer: HitlBuffer, n: int) -> HitlBuffer:
    """The buffer as it stood right after its ``n``-th label (an intervention or an
    answered query; the step included)."""
    return truncate_after(buffer, n, lambda step: step.is_label)


def _retrain(
    checkpoint: Checkpoint, buffer: HitlBuffer, method: str, config: RetrainConfig
) -> Checkpoint:
    """Retrain, keeping the incoming weights on divergence (as the product's gate would)."""
    try:
        new, _ = retrain(checkpoint, buffer, method, config)
    except RetrainDivergedError:
        return checkpoint
    new.net.eval()
    return new


def query_agreement(history: Sequence[HitlStep], switches: ActionSwitches) -> float | None:
    """The share of answered queries on which the hidden proposal flies the motion the
    overseer demonstrated (under the switches): under Q1, whose queries are a uniform
    sample of the policy's own steps, how often the policy of the moment, as sampled,
    already does what the overseer would. None without an answered query."""
    asked = [
        (s.agent_action, s.human_action)
        for s in history
        if s.demonstrated and s.human_action is not None
    ]
    if not asked:
        return None
    same = sum(effective_action(a, switches) == effective_action(h, switches) for a, h in asked)
    return same / len(asked)


def label_motions(steps: Iterable[HitlStep], switches: ActionSwitches) -> dict[str, int]:
    """How many labels (interventions and answered queries) among ``steps`` asked for each
    motion, by name (``describe_action`` of the motion flown under the switches)."""
    out: Counter[str] = Counter()
    for s in steps:
        if s.is_label and s.human_action is not None:
            out[describe_action(effective_action(s.human_action, switches))] += 1
    return dict(sorted(out.items()))


@dataclass
class FlownArm:
    """One arm's HITL flight on one seed: per budget the checkpoint that holds it and its
    label count, the last checkpoint, the episodes flown, and per budget the motions the
    labels that checkpoint learned from asked for (``label_motions``)."""

    at_budget: dict[int, tuple[Checkpoint, int]]
    checkpoint: Checkpoint
    labels: int
    episodes: list[dict[str, Any]]
    method: str
    motions_at: dict[int, dict[str, int]]
    motions: dict[str, int]  # the whole buffer's

    def budget(self, b: int) -> tuple[Checkpoint, int]:
        """The checkpoint at budget ``b`` and its labels (the last one when the run ended
        below ``b``)."""
        return self.at_budget.get(b, (self.checkpoint, self.labels))

    def budget_motions(self, b: int) -> dict[str, int]:
        """The label motions of ``budget(b)``'s training data."""
        return self.motions_at.get(b, self.motions)


def fly_product_arm(
    hitl: HitlData,
    novice_path: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
    rule: str,
    method: str | None = None,
    config: RetrainConfig | None = None,
) -> FlownArm:
    """Steps 1-3 of the module docstring: the arm's HITL episodes and its checkpoints."""
    default_method, default_config = product_default()
    method = method or default_method.value
    config = config or default_config
    torch.manual_seed(stream_seed(hitl.seed, "product", rule, method))
    env = make_env(hitl.river_seed, settings)
    checkpoint = load_checkpoint(novice_path)
    checkpoint.net.eval()
    buffer = HitlBuffer()
    top = max(product.label_budgets)
    at_budget: dict[int, tuple[Checkpoint, int]] = {}
    motions_at: dict[int, dict[str, int]] = {}
    switches = checkpoint.net.cfg.switches
    episodes: list[dict[str, Any]] = []
    for i in range(product.max_episodes):
        if buffer.n_labels >= top:
            break
        j = i % len(hitl.ic_seeds)
        overseer = make_overseer(
            hitl.overseer_model, settings, stream_seed(hitl.seed, "overseer", i)
        )
        queries = QuerySettings(
            rule=rule, label_budget=max(0, top - buffer.n_labels), min_gap=product.min_gap
        )
        planner = QueryPlanner(queries, stream_seed(hitl.seed, "queries", rule, i))
        decider = with_queries(ScriptedDecider(overseer, env), planner)
        rig = sim_rig(env, decider, ic_seed=hitl.ic_seeds[j])
        flown = fly_episode(rig, checkpoint.net, seed=stream_seed(hitl.seed, "hitl", i))
        before = checkpoint
        buffer.append_episode(list(flown.history))
        counts = planner.counts()
        episodes.append(
            {
                "episode": i,
                "ic": j,
                "steps": flown.steps,
                "interventions": flown.interventions,
                "answered": counts["queries_answered"],
                "query_agreement": query_agreement(flown.history, checkpoint.net.cfg.switches),
                "labels_total": buffer.n_labels,
                "reward": flown.total_reward,
            }
        )
        checkpoint = _retrain(before, buffer, method, config)
        for b in product.label_budgets:
            if b not in at_budget and buffer.n_labels >= b:
                cut = cut_after_labels(buffer, b)
                at_budget[b] = (_retrain(before, cut, method, config), cut.n_labels)
                motions_at[b] = label_motions(cut.steps(), switches)
    return FlownArm(
        at_budget,
        checkpoint,
        buffer.n_labels,
        episodes,
        method,
        motions_at,
        label_motions(buffer.steps(), switches),
    )


def run_product_arm(
    hitl: HitlData,
    novice_path: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
    rule: str,
    method: str | None = None,
    config: RetrainConfig | None = None,
) -> dict[str, Any]:
    """One arm on one seed (see the module docstring): per budget the labels it holds,
    the training-IC and held-out-IC rewards of its checkpoint; and the episodes flown."""
    arm = fly_product_arm(hitl, novice_path, settings, product, rule, method, config)
    env = make_env(hitl.river_seed, settings)
    evaluation = product.evaluation(settings)
    out: dict[str, Any] = {
        "rule": rule,
        "method": arm.method,
        "episodes": arm.episodes,
        "eval_episodes": evaluation.eval_episodes,  # per IC, every budget's cell
        "budgets": {},
    }
    for b in product.label_budgets:
        ck, n = arm.budget(b)
        out["budgets"][str(b)] = {
            "labels": n,
            **_evaluate(env, ck.net, hitl, evaluation),
            "label_motions": arm.budget_motions(b),
        }
    return out


def _evaluate(
    env: RiverEnv, net: RiverNet, hitl: HitlData, evaluation: ProtocolSettings
) -> dict[str, Any]:
    """Per-IC mean rewards on the training and held-out ICs, and how the flights ended."""
    ends: dict[str, EndTally] = {"final": Counter(), "heldout": Counter()}
    return {
        "final": [
            evaluate_on_ic(env, net, hitl, k, evaluation, ends["final"])
            for k in range(len(hitl.ics))
        ],
        "heldout": evaluate_heldout(net, hitl, evaluation, ends["heldout"]),
        "end_reasons": {w: dict(c) for w, c in ends.items()},
    }


def run_product_novice(
    hitl: HitlData, novice_path: Path, settings: ProtocolSettings, product: ProductSettings
) -> dict[str, Any]:
    """The novice on the same ICs with the same episode count as the arms' checkpoints."""
    net = load_net(novice_path)
    env = make_env(hitl.river_seed, settings)
    evaluation = product.evaluation(settings)
    return {**_evaluate(env, net, hitl, evaluation), "eval_episodes": evaluation.eval_episodes}


def run_product_ceilings(
    hitl: HitlData, novice_path: Path, settings: ProtocolSettings, product: ProductSettings
) -> dict[str, Any]:
    """BC of the overseer on n uniformly random labelled steps of the seed's HITL data,
    nested draws (draw d's first n steps for every n), ``bc_draws`` draws: per budget
    the per-draw training-IC and held-out-IC rewards."""
    if hitl.labels is None:
        raise ValueError("the random-label ceiling needs HITL data with record_labels=True")
    env = make_env(hitl.river_seed, settings)
    evaluation = product.evaluation(settings)
    novice = load_net(novice_path)
    out: dict[str, Any] = {str(b): {"final": [], "heldout": []} for b in product.label_budgets}
    out["eval_episodes"] = evaluation.eval_episodes
    for d in range(product.bc_draws):
        gen_seed = stream_seed(hitl.seed, "product-bc", d)
        for b in product.label_budgets:
            # The same generator seed for every n: the same permutation, so draws nest.
            gen = torch.Generator().manual_seed(gen_seed)
            net, _ = clone_overseer(
                novice,
                hitl.buffer,
                hitl.labels,
                steps=settings.bc_steps,
                lr=settings.bc_lr,
                label_budget=b,
                generator=gen,
            )
            out[str(b)]["final"].append(
                [evaluate_on_ic(env, net, hitl, k, evaluation) for k in range(len(hitl.ics))]
            )
            out[str(b)]["heldout"].append(evaluate_heldout(net, hitl, evaluation))
    return out


# The learner variants the product sweep compares with the default: name -> (what it
# changes, in the report's words; the change to the default's retrain config).
LEARNER_VARIANTS: dict[str, tuple[str, Callable[[RetrainConfig], RetrainConfig]]] = {
    "default": ("the default", lambda c: c),
    "focops": ("adding SPAR-H's reward head and FOCOPS", lambda c: replace(c, q_focops=True)),
    "no_mirror": ("removing the mirror images", lambda c: replace(c, q_mirror=False)),
    "no_anchor": ("removing the anchor on approvals", lambda c: replace(c, q_anchor_weight=0.0)),
    "steps300": (
        "3x the gradient steps",
        lambda c: replace(c, steps_per_epoch=3 * c.steps_per_epoch),
    ),
    "lr1e-3": ("lr 1e-3 instead of 3e-3", lambda c: replace(c, lr=1e-3)),
}


def ablation_config(name: str) -> tuple[str, RetrainConfig]:
    """The method and retrain config of a learner variant (``LEARNER_VARIANTS``) by name."""
    if name not in LEARNER_VARIANTS:
        known = ", ".join(LEARNER_VARIANTS)
        raise ValueError(f"unknown learner variant {name!r}; known: {known}")
    method, cfg = product_default()
    return method.value, LEARNER_VARIANTS[name][1](cfg)


def variant_meaning(name: str) -> str:
    """What a learner variant changes in the default, in the report's words (its name when
    the variant is unknown, e.g. in an older sweep record)."""
    entry = LEARNER_VARIANTS.get(name)
    return entry[0] if entry else name
