"""Evaluation noise: how many sampled episodes per IC the product protocol flies.

``python -m bench.paper.eval_noise [--seeds 190-199] [--episodes 6] [--workers 2]
[--quick]`` flies the product default (its rule, to its label budget) on protocol seeds
reserved for choosing only (``product_sweep.check_reserved``), then evaluates its
checkpoint and the novice ``--episodes`` times on each training and held-out IC, and
writes ``eval_noise.json``.

Why: an evaluation episode is one sampled flight whose reward is close to all or nothing
(a crash in the first seconds, or most of the river), so a per-seed mean over five ICs of
one episode each carries sampling noise of the order of the differences between seeds,
and a paired t-interval over five seeds widens with it.

The record (``noise_table``), for every k up to ``--episodes``, gives per IC set the
means, the ratio to the novice, the paired interval of the per-seed difference and its
spread, where the evaluation at k is the first k episodes of each IC (the streams nest,
``bench.paper.solo_flights.evaluate_episodes_on_ic``). Beside it (``variance_components``), from all
the episodes at once: the sampling variance of a seed's mean difference at one episode
per IC, s_n^2 = mean over seeds of (1/I^2) sum_i var_r(d_sir) (d = learned - novice on
the same stream; I ICs), the between-seed variance s_b^2 = var_s(D_s) - s_n^2 / K, and the
factor by which sampling noise inflates the spread at k episodes,
sqrt((s_b^2 + s_n^2 / k) / s_b^2).

The choice (``choose_episodes``): the fewest episodes whose inflation is at most
``INFLATION_TOLERANCE`` on both IC sets (all of them measured when none is);
``ProductSettings.eval_episodes`` must equal it (``eval_episodes_check``; the product
report shows the factors and the check).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.paper.product import (
    ProductSettings,
    fly_product_arm,
    product_frame,
)
from bench.paper.protocol import ProtocolSettings, load_net, make_env
from bench.paper.reserved_runs import parse_reserved_run, reserved_parser
from bench.paper.results_files import read_record
from bench.paper.solo_flights import evaluate_episodes_on_ic, evaluate_heldout_episodes
from bench.paper.stats import paired_t_interval
from core.learn.product_default import product_default_queries
from core.model.river_net import RiverNet

EVAL_NOISE_FILE = "eval_noise.json"
IC_SETS = ("final", "heldout")  # training ICs, held-out ICs (the report's names)
# Sampling noise that adds at most 10 % to the spread of per-seed differences leaves the
# seeds' own differences to decide an interval; fixed before any run.
INFLATION_TOLERANCE = 1.1


def _episodes(net: RiverNet, hitl: Any, settings: ProtocolSettings) -> dict[str, Any]:
    env = make_env(hitl.river_seed, settings)
    return {
        "final": [
            evaluate_episodes_on_ic(env, net, hitl, i, settings) for i in range(len(hitl.ics))
        ],
        "heldout": evaluate_heldout_episodes(net, hitl, settings),
    }


def seed_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings, episodes: int
) -> dict[str, Any]:
    """One seed: the product default flown to its budget, then it and the novice
    evaluated ``episodes`` times per IC (rewards per IC, per episode)."""
    queries = product_default_queries()
    budget = min(queries.label_budget, max(product.label_budgets))
    hitl = product_frame(seed, settings, product.overseer_model)
    # The protocol's own budgets: the checkpoint at the budget is the one its arm evaluates.
    arm = fly_product_arm(hitl, novice, settings, product, queries.rule)
    checkpoint, labels = arm.budget(budget)
    evaluation = replace(settings, eval_episodes=episodes)
    return {
        "seed": seed,
        "labels": labels,
        "learned": _episodes(checkpoint.net, hitl, evaluation),
        "novice": _episodes(load_net(novice), hitl, evaluation),
    }


def _per_seed_means(rewards: Sequence[Sequence[float]], k: int) -> float:
    return float(np.mean([r[:k] for r in rewards]))


def noise_table(records: Sequence[Mapping[str, Any]], episodes: int) -> dict[str, Any]:
    """Per k (1..episodes) and IC set: the learned and novice means, their ratio, the
    paired t-interval of the per-seed difference and its standard deviation."""
    table: dict[str, Any] = {}
    for k in range(1, episodes + 1):
        row: dict[str, Any] = {}
        for ics in IC_SETS:
            learned = [_per_seed_means(r["learned"][ics], k) for r in records]
            novice = [_per_seed_means(r["novice"][ics], k) for r in records]
            diff = np.subtract(learned, novice)
            row[ics] = {
                "learned": float(np.mean(learned)),
                "novice": float(np.mean(novice)),
                "ratio": float(np.mean(learned) / np.mean(novice)) if np.mean(novice) else None,
                "versus_novice": paired_t_interval(learned, novice).to_dict(),
                "sd_difference": float(np.std(diff, ddof=1)) if len(diff) > 1 else 0.0,
            }
        table[str(k)] = row
    return table


def variance_components(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per IC set, from every episode: s_n^2, s_b^2 and the inflation at each k (see the
    module docstring). s_b^2 <= 0 (the spread is all sampling noise) gives no factor."""
    out: dict[str, Any] = {}
    for ics in IC_SETS:
        d = np.array(
            [np.subtract(r["learned"][ics], r["novice"][ics]) for r in records], dtype=float
        )  # (seeds, ICs, episodes), paired by stream
        n_seeds, n_ics, k_max = d.shape
        if n_seeds < 2 or k_max < 2:
            raise ValueError("variance components need >= 2 seeds and >= 2 episodes per IC")
        sampling = float(np.mean(np.var(d, axis=2, ddof=1).sum(axis=1) / n_ics**2))
        between = float(np.var(d.mean(axis=(1, 2)), ddof=1) - sampling / k_max)
        inflation = {
            str(k): float(np.sqrt((between + sampling / k) / between)) if between > 0 else None
            for k in range(1, k_max + 1)
        }
        out[ics] = {"sampling_var_one_episode": sampling, "between_seed_var": between}
        out[ics]["inflation"] = inflation
    return out


def choose_episodes(components: Mapping[str, Any], tolerance: float = INFLATION_TOLERANCE) -> int:
    """The fewest episodes per IC whose inflation is at most ``tolerance`` on every IC
    set; the most measured when none is (or when the spread is all sampling noise)."""
    ks = sorted({int(k) for ics in IC_SETS for k in components[ics]["inflation"]})
    if not ks:
        raise ValueError("no episode counts to choose from")
    for k in ks:
        factors = [components[ics]["inflation"].get(str(k)) for ics in IC_SETS]
        if all(f is not None and f <= tolerance for f in factors):
            return k
    return ks[-1]


def eval_episodes_check(
    record: Mapping[str, Any] | None, eval_episodes: int, sweep_eval_episodes: int | None = None
) -> dict[str, Any]:
    """Whether a product protocol that flies ``eval_episodes`` per IC follows the recorded
    choice, and the product sweep whose choice it reports flew the same count
    (``sweep_eval_episodes``; None when no sweep is reported). ``matches`` is None
    without a record."""
    out: dict[str, Any] = {
        "eval_episodes": eval_episodes,
        "sweep_eval_episodes": sweep_eval_episodes,
    }
    if record is None:
        return {**out, "matches": None, "choice": None}
    sweep_ok = sweep_eval_episodes is None or sweep_eval_episodes == eval_episodes
    return {
        **out,
        "matches": record["choice"] == eval_episodes and sweep_ok,
        "choice": record["choice"],
        "quick": bool(record.get("quick")),
        "seeds": record.get("seeds"),
    }


def noise_summary(
    record: Mapping[str, Any] | None, eval_episodes: int, sweep_eval_episodes: int | None = None
) -> dict[str, Any] | None:
    """What a report says of the record (its table, components and choice, not its
    rewards) and the check against the episode counts flown; None without a record."""
    if record is None:
        return None
    keep = ("seeds", "episodes", "quick", "tolerance", "table", "components", "choice")
    check = eval_episodes_check(record, eval_episodes, sweep_eval_episodes)
    return {**{k: record.get(k) for k in keep}, "check": check}


def read_eval_noise(out: Path) -> dict[str, Any] | None:
    """The noise record a report checks the product protocol against (``read_record``)."""
    return read_record(out, EVAL_NOISE_FILE)


def _factor(f: float | None) -> str:
    return "-" if f is None else f"{f:.3f}"


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, refuse unreserved seeds, run, write eval_noise.json."""
    p = reserved_parser("python -m bench.paper.eval_noise", 6, "sampled episodes per IC (>= 2)")
    # Two seeds at least for a spread over seeds, two episodes to compare counts.
    run = parse_reserved_run(p, argv, min_episodes=2, min_seeds=2)
    if run is None:
        return 2
    t0 = time.perf_counter()
    records = run.records(seed_task)
    table = noise_table(records, run.episodes)
    components = variance_components(records)
    out = {
        "seeds": run.seeds,
        "episodes": run.episodes,
        "quick": run.quick,
        "tolerance": INFLATION_TOLERANCE,
        "table": table,
        "components": components,
        "choice": choose_episodes(components),
        "records": records,
        "wall_s": time.perf_counter() - t0,
    }
    run.out.mkdir(parents=True, exist_ok=True)
    (run.out / EVAL_NOISE_FILE).write_text(json.dumps(out, sort_keys=True, indent=1) + "\n")
    for k, row in table.items():
        cells = "  ".join(
            f"{ics} {row[ics]['learned']:.2f}/{row[ics]['novice']:.2f} "
            f"sd {row[ics]['sd_difference']:.2f} x{_factor(components[ics]['inflation'][k])}"
            for ics in IC_SETS
        )
        print(f"k={k}  {cells}")
    print(f"choice: {out['choice']} episodes per IC; wall {out['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
