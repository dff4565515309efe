"""Motion recall: which of the overseer's motions the product default flies on its own.

``python -m bench.paper.motion_recall [--seeds 190-199] [--episodes 1] [--workers 2]
[--quick]`` flies the product default (its rule, to its label budget) on protocol seeds
reserved for choosing only (``product_sweep.check_reserved``), then flies its checkpoint
and the novice alone from every training and held-out IC, ``--episodes`` sampled flights
each on the evaluation's own streams, and at every step asks the overseer (the protocol's
model, without letting it act) which motion it would fly. It writes ``motion_recall.json``.

Why: the endings table (``product_endings``) says the default mostly leaves the corridor
sideways; label scaling says twice the labels do not help. A mean reward cannot say which
motions the learner flies where the overseer it learns from would fly them. Per motion m
(the overseer's best action's motion under the switches),

    recall(m) = #{t : mu(a_t) = m, b_t = m} / #{t : b_t = m},

with a_t the policy's sampled proposal (it flew: nobody overrides) and b_t the overseer's
best action, pooled over the seeds' steps. ``correction`` pools every m but forward: the
steps on which the overseer's best motion is a turn, a side step, a climb, a descent or a
hold. (Not every such step needs one: the conservative overseer lets a safe proposal
through, so these are the steps on which it would fly otherwise, not those on which it
would step in.) ``before_failure`` looks at the last ``LAST_STEPS`` steps of every flight
that ended in a failure (not Success or the step limit) the same way. Per IC set and
seed, the correction recall of the default and of the novice, and the paired t-interval
of their difference (one per IC set). The figures describe; there is no verdict.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bench.paper.product import (
    ProductSettings,
    fly_product_arm,
    product_frame,
)
from bench.paper.product_endings import NOT_FAILURES
from bench.paper.protocol import (
    HitlData,
    ProtocolSettings,
    load_net,
    make_env,
    make_overseer,
)
from bench.paper.reserved_runs import parse_reserved_run, reserved_parser
from bench.paper.results_files import read_record
from bench.paper.seeding import stream_seed
from bench.paper.solo_flights import end_name, eval_ics, eval_seeds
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
# The steps before a failure ending that ``before_failure`` looks at, fixed a priori: a
# little more than the overseer's search horizon (6 steps), so the window holds the steps
# on which it would still have seen the ending coming (some may have had no safe option).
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
    river, ic_seeds = eval_ics(hitl, where)
    env = make_env(river, settings)
    overseer = make_overseer(hitl.overseer_model, settings, stream_seed(hitl.seed, "watch"))
    every: Counter[tuple[str, str]] = Counter()
    last: Counter[tuple[str, str]] = Counter()
    flights: list[dict[str, Any]] = []
    for i, ic_seed in enumerate(ic_seeds):
        for seed in eval_seeds(hitl, where, i, episodes):
            watch = OverseerWatch(overseer, env)
            flown = fly_episode(
                sim_rig(env, watch, ic_seed=ic_seed),
                net,
                seed=seed,
                greedy=settings.eval_greedy,
            )
            end = end_name(flown.end_reason)
            tally_flight(watch.pairs, end, every, last)
            flights.append({"end": end, "steps": flown.steps, "reward": flown.total_reward})
    return {
        "confusion": _nested(every),
        "before_failure": _nested(last),
        "ends": dict(sorted(Counter(f["end"] for f in flights).items())),
        "flights": flights,
    }


def tally_flight(
    pairs: Sequence[tuple[str, str]],
    end: str,
    every: Counter[tuple[str, str]],
    last: Counter[tuple[str, str]],
) -> None:
    """Count one flight's (overseer's, policy's) motions into ``every``, and its last
    ``LAST_STEPS`` into ``last`` when it ended in a failure."""
    every.update(pairs)
    if end not in NOT_FAILURES:
        last.update(pairs[-LAST_STEPS:])


def _nested(pairs: Counter[tuple[str, str]]) -> Confusion:
    out: Confusion = {}
    for (best, flown), n in sorted(pairs.items()):
        out.setdefault(best, {})[flown] = n
    return out


def seed_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings, episodes: int
) -> dict[str, Any]:
    """One seed: the product default flown to its budget, then it and the novice watched."""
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
            label = "**any motion but forward**" if m == "correction" else m
            lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
        bf = [_share(cell[who]["before_failure"]["correction"]) for who in WHO]
        lines.append(
            f"| any but forward, last {LAST_STEPS} steps before a failure | {bf[0]} | {bf[1]} |"
        )
        d = cell["default_minus_novice"]
        if d is not None:
            lines += [
                "",
                f"Any motion but forward, default minus novice over {d['n']} seeds (paired t): "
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
    whether it flew the product default of this code in the full protocol (``matches``: a
    record flown with other constants describes another learner, a ``--quick`` one a
    smoke test)."""
    return {
        "seeds": list(record["seeds"]),
        "episodes": record["episodes"],
        "quick": record["quick"],
        "last_steps": record["last_steps"],
        "view": record["view"],
        "default": record.get("default"),
        "matches": not record["quick"] and record.get("default") == product_default_record(),
    }


def recall_section(summary: Mapping[str, Any] | None) -> list[str]:
    """The product report's lines (none without a record)."""
    if not summary:
        return []
    if summary["matches"]:
        flown = "the product default of this code"
    elif summary["quick"]:
        flown = "**the quick smoke-test settings, not the protocol's**"
    else:
        flown = "**another learner than this code's product default**"
    held = summary["view"]["heldout"]
    fwd, d, bf = (
        [held[who][part].get(m, {}).get("share") for who in WHO]
        for part, m in (
            ("recall", FORWARD),
            ("recall", "correction"),
            ("before_failure", "correction"),
        )
    )
    diff = held["default_minus_novice"]
    gist = ""
    if None not in (*fwd, *d, *bf) and diff is not None:
        gist = (
            f" On held-out ICs the default flies forward on {100 * fwd[0]:.0f} % of the steps "
            f"where that is the overseer's best motion (the novice {100 * fwd[1]:.0f} %), the "
            f"overseer's other motions on {100 * d[0]:.0f} % (the novice {100 * d[1]:.0f} %; "
            f"default minus novice per seed {100 * diff['mean']:+.1f} points "
            f"[{100 * diff['ci95'][0]:+.1f}, {100 * diff['ci95'][1]:+.1f}], paired t), and "
            f"on {100 * bf[0]:.0f} % (the novice {100 * bf[1]:.0f} %) in the last "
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


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, refuse unreserved seeds, run, write motion_recall.json, print the tables."""
    p = reserved_parser("python -m bench.paper.motion_recall", 1, "sampled flights per IC (>= 1)")
    run = parse_reserved_run(p, argv)
    if run is None:
        return 2
    t0 = time.perf_counter()
    records = run.records(seed_task)
    view = recall_view(records)
    out = {
        "seeds": run.seeds,
        "episodes": run.episodes,
        "quick": run.quick,
        "last_steps": LAST_STEPS,
        "default": product_default_record(),
        "product_settings": run.product.to_dict(),
        "view": view,
        "records": records,
        "wall_s": time.perf_counter() - t0,
    }
    run.out.mkdir(parents=True, exist_ok=True)
    (run.out / MOTION_RECALL_FILE).write_text(json.dumps(out, sort_keys=True, indent=1) + "\n")
    print("\n".join(recall_table(view)))
    print(f"wall {out['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
