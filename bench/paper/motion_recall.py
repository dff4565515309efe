"""Motion recall: which of the overseer's motions the product default flies on its own.

``python -m bench.paper.motion_recall [--seeds 190-199] [--episodes 1] [--workers 2]
[--quick]`` flies the product default (its rule, to its label budget) on protocol seeds
reserved for choosing only (``product_sweep.check_reserved``), then flies its checkpoint
and the novice alone from every training and held-out IC, ``--episodes`` sampled flights
each on the evaluation's own streams, and at every step asks the overseer (the protocol's
model, without letting it act) which motion it would fly. It writes ``motion_recall.json``.

Why: the endings table (``product_endings``) says the default mostly leaves the corridor
sideways; label scaling says twice the labels do not help. Both are consistent with a
learner that flies forward well and corrections badly, which a mean reward cannot show.
Per motion m the overseer would fly (its best action's motion under the switches),

    recall(m) = #{t : mu(a_t) = m, b_t = m} / #{t : b_t = m},

with a_t the policy's sampled proposal (it flew: nobody overrides) and b_t the overseer's
best action, pooled over the seeds' steps. A *correction* is any motion but forward;
``correction`` pools them. ``before_failure`` looks at the last ``LAST_STEPS`` steps of
every flight that ended in a failure (not Success or the step limit): how many of them
the overseer would have corrected, and on how many of those the policy flew the
correction. Per seed, the correction recall of the default and of the novice, and the
paired t-interval of their difference. The figures describe; the one interval is the only
comparison, so there is no verdict.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from bench.paper.product import (
    ProductSettings,
    fly_product_arm,
    product_frame,
    quick_product_settings,
)
from bench.paper.product_endings import NOT_FAILURES
from bench.paper.product_sweep import SweepSeedError, parse_reserved_seeds
from bench.paper.protocol import (
    HitlData,
    ProtocolSettings,
    load_net,
    make_env,
    make_overseer,
    quick_settings,
)
from bench.paper.results_files import PAPER_RESULTS, read_record
from bench.paper.seeding import stream_seed
from bench.paper.stats import paired_t_interval
from core.actions import NOOP_INDEX, ActionSwitches, describe_action, effective_action
from core.learn.product_default import product_default_queries, product_default_record
from core.model.river_net import RiverNet
from core.overseer.scripted import ScriptedOverseer
from core.runner import fly_episode, sim_rig
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, DecisionOrigin
from core.sim import RiverEnv

MOTION_RECALL_FILE = "motion_recall.json"
FORWARD = describe_action((NOOP_INDEX, NOOP_INDEX, 0, NOOP_INDEX))
# The steps before a failure ending that ``before_failure`` looks at: about the overseer's
# lookahead, the stretch in which a correction still changes the ending; fixed a priori.
LAST_STEPS = 8
WHERE = ("heldout", "final")  # held-out ICs first, as the report
WHO = ("default", "novice")

Confusion = dict[str, dict[str, int]]  # overseer's motion -> policy's motion -> steps


class OverseerWatch:
    """A decider that approves every proposal (the flight is the evaluation's) and records,
    per step, the motion the proposal flies and the one the overseer would fly."""

    def __init__(self, overseer: ScriptedOverseer, env: RiverEnv) -> None:
        self.overseer = overseer
        self.env = env
        self.pairs: list[tuple[str, str]] = []  # (overseer's motion, policy's motion)

    def decide(self, request: DecisionRequest) -> Decision:
        """Approve; first note the overseer's best motion (it leaves the env as it was)."""
        sw = self.env.config.switches
        best = self.overseer.best_action(self.env)
        self.pairs.append((_motion(best, sw), _motion(request.proposal.action, sw)))
        return Decision(origin=DecisionOrigin.AUTO)


def _motion(action: Sequence[int], switches: ActionSwitches) -> str:
    return describe_action(effective_action(action, switches))


def watched_flights(
    net: RiverNet, hitl: HitlData, settings: ProtocolSettings, episodes: int, where: str
) -> dict[str, Any]:
    """``episodes`` flights of ``net`` alone from each IC of ``where`` on the evaluation's
    streams (``solo_flights``): the confusion over all steps, the one over the last
    ``LAST_STEPS`` steps of failed flights, the endings and the rewards."""
    heldout = where == "heldout"
    env = make_env(hitl.heldout_river_seed if heldout else hitl.river_seed, settings)
    ic_seeds = hitl.heldout_ic_seeds if heldout else hitl.ic_seeds
    stream = "heldout-eval" if heldout else "eval"
    overseer = make_overseer(hitl.overseer_model, settings, stream_seed(hitl.seed, "watch"))
    every: Counter[tuple[str, str]] = Counter()
    last: Counter[tuple[str, str]] = Counter()
    ends: Counter[str] = Counter()
    rewards = []
    for i, ic_seed in enumerate(ic_seeds):
        for r in range(episodes):
            watch = OverseerWatch(overseer, env)
            flown = fly_episode(
                sim_rig(env, watch, ic_seed=ic_seed),
                net,
                seed=stream_seed(hitl.seed, stream, i, r),
                greedy=settings.eval_greedy,
            )
            end = flown.end_reason.value if flown.end_reason is not None else "none"
            ends[end] += 1
            rewards.append(flown.total_reward)
            every.update(watch.pairs)
            if end not in NOT_FAILURES:
                last.update(watch.pairs[-LAST_STEPS:])
    return {
        "confusion": _nested(every),
        "before_failure": _nested(last),
        "ends": dict(sorted(ends.items())),
        "rewards": rewards,
    }


def _nested(pairs: Counter[tuple[str, str]]) -> Confusion:
    out: Confusion = {}
    for (best, flown), n in sorted(pairs.items()):
        out.setdefault(best, {})[flown] = n
    return out


def seed_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings, episodes: int
) -> dict[str, Any]:
    """One seed: the product default flown to its budget, then it and the novice watched."""
    torch.set_num_threads(1)
    queries = product_default_queries()
    budget = min(queries.label_budget, max(product.label_budgets))
    hitl = product_frame(seed, settings, product.overseer_model)
    checkpoint, labels = fly_product_arm(hitl, novice, settings, product, queries.rule).budget(
        budget
    )
    nets = {"default": checkpoint.net, "novice": load_net(novice)}
    return {
        "seed": seed,
        "labels": labels,
        **{
            who: {w: watched_flights(net, hitl, settings, episodes, w) for w in WHERE}
            for who, net in nets.items()
        },
    }


def recall(confusion: Confusion) -> dict[str, Any]:
    """Per overseer motion (and ``correction``, every motion but forward): the steps on
    which the overseer would fly it, those on which the policy did, and their share."""
    out: dict[str, Any] = {}
    pooled = {"steps": 0, "flown": 0}
    for best, row in confusion.items():
        n, k = sum(row.values()), row.get(best, 0)
        out[best] = {"steps": n, "flown": k, "share": k / n if n else None}
        if best != FORWARD:
            pooled["steps"] += n
            pooled["flown"] += k
    share = pooled["flown"] / pooled["steps"] if pooled["steps"] else None
    out["correction"] = {**pooled, "share": share}
    return out


def _pool(confusions: Sequence[Confusion]) -> Confusion:
    total: Counter[tuple[str, str]] = Counter()
    for c in confusions:
        total.update({(b, f): n for b, row in c.items() for f, n in row.items()})
    return _nested(total)


def recall_view(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per IC set: each policy's pooled recall and before-failure recall, per seed their
    correction recall, and the paired interval of default minus novice over the seeds on
    which both met a correction (None with fewer than 2)."""
    view: dict[str, Any] = {}
    for where in WHERE:
        cell: dict[str, Any] = {}
        per_seed: dict[str, list[float | None]] = {}
        for who in WHO:
            flights = [r[who][where] for r in records]
            cell[who] = {
                "recall": recall(_pool([f["confusion"] for f in flights])),
                "before_failure": recall(_pool([f["before_failure"] for f in flights])),
                "steps": sum(sum(row.values()) for f in flights for row in f["confusion"].values()),
            }
            per_seed[who] = [recall(f["confusion"])["correction"]["share"] for f in flights]
        both = [
            (d, n)
            for d, n in zip(per_seed["default"], per_seed["novice"], strict=True)
            if d is not None and n is not None
        ]
        diff = None
        if len(both) >= 2:  # one pair has no spread: no interval
            diff = paired_t_interval([d for d, _ in both], [n for _, n in both]).to_dict()
        cell["correction_per_seed"] = per_seed
        cell["default_minus_novice"] = diff
        view[where] = cell
    return view


def recall_table(view: Mapping[str, Any]) -> list[str]:
    """Markdown: per IC set and policy, recall per overseer motion, before a failure."""
    lines = []
    for where in WHERE:
        cell = view[where]
        name = "held-out ICs" if where == "heldout" else "training ICs"
        motions = sorted(
            {m for who in WHO for m in cell[who]["recall"] if m != "correction"},
            key=lambda m: (m != FORWARD, m),
        )
        lines += [
            f"{name}: the share of steps on which the policy flew the overseer's motion "
            "(steps on which the overseer would fly it)",
            "",
            "| overseer's motion | default | novice |",
            "|---|---|---|",
        ]
        for m in [*motions, "correction"]:
            cells = [_share(cell[who]["recall"].get(m)) for who in WHO]
            label = "**any correction**" if m == "correction" else m
            lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
        bf = [_share(cell[who]["before_failure"]["correction"]) for who in WHO]
        lines.append(
            f"| correction, last {LAST_STEPS} steps before a failure | {bf[0]} | {bf[1]} |"
        )
        d = cell["default_minus_novice"]
        if d is not None:
            lines += [
                "",
                f"Correction recall, default minus novice over {d['n']} seeds (paired t): "
                f"{100 * d['mean']:+.1f} points "
                f"[{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]",
            ]
        lines.append("")
    return lines


def _share(r: Mapping[str, Any] | None) -> str:
    if not r or r["share"] is None:
        return "-"
    return f"{100 * r['share']:.0f} % ({r['steps']})"


def read_motion_recall(out: Path) -> dict[str, Any] | None:
    """The committed record a report reads (``read_record``), or None."""
    return read_record(out, MOTION_RECALL_FILE)


def recall_summary(record: Mapping[str, Any]) -> dict[str, Any]:
    """What the product report shows of a record: its view and where it came from, and
    whether it flew the product default of this code (``matches``: a record flown with
    other constants describes another learner)."""
    return {
        "seeds": list(record["seeds"]),
        "episodes": record["episodes"],
        "quick": record["quick"],
        "last_steps": record["last_steps"],
        "view": record["view"],
        "default": record.get("default"),
        "matches": record.get("default") == product_default_record(),
    }


def recall_section(summary: Mapping[str, Any] | None) -> list[str]:
    """The product report's lines (none without a record)."""
    if not summary:
        return []
    flown = (
        "the product default of this code"
        if summary["matches"]
        else ("**another learner than this code's product default**")
    )
    held = summary["view"]["heldout"]
    d, n = (held[who]["recall"]["correction"]["share"] for who in WHO)
    bf = held["default"]["before_failure"]["correction"]["share"]
    fwd = held["default"]["recall"].get(FORWARD, {}).get("share")
    gist = ""
    if None not in (d, n, bf, fwd):
        gist = (
            f" On held-out ICs the default flies the overseer's forward on {100 * fwd:.0f} % "
            f"of the steps where the overseer would, but its corrections on {100 * d:.0f} % "
            f"(the novice {100 * n:.0f} %), and on {100 * bf:.0f} % in the last "
            f"{summary['last_steps']} steps before a failure."
        )
    return [
        "",
        f"### Which motions the default flies (reserved seeds {summary['seeds']})",
        "",
        "`bench.paper.motion_recall`: the default at its label budget and the novice, flying "
        f"alone ({summary['episodes']} sampled episode(s) per IC on the evaluation's streams), "
        "with the overseer asked at every step which motion it would fly; the record was "
        f"flown with {flown}.{gist}",
        "",
        *recall_table(summary["view"]),
    ]


def run(
    seeds: Sequence[int],
    novice: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
    episodes: int,
    workers: int,
) -> list[dict[str, Any]]:
    """Every seed's task, ``workers`` at a time."""
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futs = [pool.submit(seed_task, s, novice, settings, product, episodes) for s in seeds]
        return [f.result() for f in futs]


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, refuse unreserved seeds, run, write motion_recall.json, print the tables."""
    p = argparse.ArgumentParser(prog="python -m bench.paper.motion_recall")
    p.add_argument("--seeds", default="190-199", help="first-last, reserved seeds only")
    p.add_argument("--episodes", type=int, default=1, help="sampled flights per IC (>= 1)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--novice", type=Path, default=None)
    p.add_argument("--out", type=Path, default=PAPER_RESULTS)
    ns = p.parse_args(argv)
    try:
        seeds = parse_reserved_seeds(ns.seeds)
        if ns.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {ns.episodes}")
        if ns.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {ns.workers}")
    except (ValueError, SweepSeedError) as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    from core.model import novice as shipped

    novice = ns.novice or shipped.novice_path()
    settings = replace(quick_settings() if ns.quick else ProtocolSettings(), online=None)
    product = quick_product_settings() if ns.quick else ProductSettings()
    t0 = time.perf_counter()
    records = run(seeds, novice, settings, product, ns.episodes, ns.workers)
    view = recall_view(records)
    out = {
        "seeds": seeds,
        "episodes": ns.episodes,
        "quick": ns.quick,
        "last_steps": LAST_STEPS,
        "default": product_default_record(),
        "view": view,
        "records": records,
        "wall_s": time.perf_counter() - t0,
    }
    ns.out.mkdir(parents=True, exist_ok=True)
    (ns.out / MOTION_RECALL_FILE).write_text(json.dumps(out, sort_keys=True, indent=1) + "\n")
    print("\n".join(recall_table(view)))
    print(f"wall {out['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
