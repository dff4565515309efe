"""The product sweep: choose the product default's query rule and learner on reserved seeds.

``python -m bench.paper.product_sweep [--seeds 190-194] [--workers 2] [--quick]`` flies
the product protocol (``bench.paper.product``) on protocol seeds reserved for choosing
(``RESERVED_SEEDS``, 190-199) only, and refuses any other seed, as ``--sweep`` does:
every query rule with the default learner, and each learner variant
(``product.ablation_config``: SPAR-H's reward head + FOCOPS, no anchor, 3x the steps,
a lower lr) with Q1; the Q1 control flies on to twice the largest budget
(``label_scaling``: would more labels help the default at all?). It writes
``product_sweep.json`` with the per-seed rewards and the choice:

- rule: the rule (Q2 or Q3) whose paired t-interval of the difference to Q1 at the
  largest budget (mean of training and held-out ICs per seed) lies above zero, the
  larger mean if both do; else Q1, the control.
- learner: a variant replaces the default only if its paired interval against the
  default (Q1, largest budget, same score) lies above zero.

The paper report checks that ``core.learn.product_default``'s constants equal it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.paper.product import (
    LEARNER_VARIANTS,
    ProductSettings,
    ablation_config,
    product_frame,
    quick_product_settings,
    run_product_arm,
    run_product_novice,
)
from bench.paper.protocol import ProtocolSettings, quick_settings
from bench.paper.results_files import PAPER_RESULTS, read_record
from bench.paper.seeding import RESERVED_SEEDS
from bench.paper.stats import paired_t_interval

PRODUCT_SWEEP_FILE = "product_sweep.json"
VARIANTS: tuple[str, ...] = tuple(v for v in LEARNER_VARIANTS if v != "default")
# The control arm (Q1, default learner) flies on to this many times the largest budget,
# so the sweep also measures whether more labels would help the default at all. Its
# checkpoints at the ordinary budgets are the ones it would have without (the same
# streams; the checkpoint at n is cut after the n-th label), so nothing else changes.
SCALED_BUDGET_FACTOR = 2


def read_product_sweep(out: Path) -> dict[str, Any] | None:
    """The product sweep a report checks the product default against (``read_record``)."""
    return read_record(out, PRODUCT_SWEEP_FILE)


class SweepSeedError(ValueError):
    """A seed outside the reserved range: nothing may be chosen on a reported seed."""


def check_reserved(seeds: Sequence[int]) -> None:
    """Raise ``SweepSeedError`` unless every seed is reserved for choosing."""
    bad = [s for s in seeds if s not in RESERVED_SEEDS]
    if bad or not seeds:
        raise SweepSeedError(
            f"choices are made on the reserved seeds {RESERVED_SEEDS.start}.."
            f"{RESERVED_SEEDS.stop - 1} only, got {list(seeds)}"
        )


def parse_reserved_seeds(text: str) -> list[int]:
    """``first-last`` (or one seed) as a list; ``ValueError`` if it is not one,
    ``SweepSeedError`` unless every seed is reserved for choosing."""
    first, _, last = text.partition("-")
    lo, hi = int(first), int(last or first)
    if hi < lo:
        raise ValueError(f"seeds are first-last with first <= last, got {text!r}")
    seeds = list(range(lo, hi + 1))
    check_reserved(seeds)
    return seeds


def _init_worker() -> None:
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


def _seed_task(
    seed: int,
    novice: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
    arms: list[tuple[str, str]],
) -> dict[str, Any]:
    hitl = product_frame(seed, settings, product.overseer_model)
    out: dict[str, Any] = {
        "seed": seed,
        "novice": run_product_novice(hitl, novice, settings, product),
    }
    out["arms"] = {}
    for rule, variant in arms:
        method, config = ablation_config(variant)
        flown = scaled_settings(product) if (rule, variant) == ("Q1", "default") else product
        res = run_product_arm(hitl, novice, settings, flown, rule, method, config)
        out["arms"][arm_name(rule, variant)] = res
    return out


def scaled_settings(product: ProductSettings) -> ProductSettings:
    """The control arm's settings: one more budget, ``SCALED_BUDGET_FACTOR`` x the largest,
    and as many more episodes to reach it."""
    top = max(product.label_budgets)
    return replace(
        product,
        label_budgets=(*product.label_budgets, SCALED_BUDGET_FACTOR * top),
        max_episodes=SCALED_BUDGET_FACTOR * product.max_episodes,
    )


def label_scaling(
    records: list[dict[str, Any]], product: ProductSettings, novice: list[float]
) -> dict[str, Any] | None:
    """The control arm at the scaled budget against itself at the largest budget (paired
    t over seeds), or None when the records have no scaled budget."""
    top = max(product.label_budgets)
    scaled = SCALED_BUDGET_FACTOR * top
    if not records or any(
        str(scaled) not in r["arms"].get("Q1", {}).get("budgets", {}) for r in records
    ):
        return None
    per = [seed_score(r, "Q1", scaled) for r in records]
    base = [seed_score(r, "Q1", top) for r in records]
    return {
        "budget": scaled,
        "base_budget": top,
        "per_seed": per,
        "mean": float(np.mean(per)),
        "base_mean": float(np.mean(base)),
        "labels": [r["arms"]["Q1"]["budgets"][str(scaled)]["labels"] for r in records],
        "versus_base": paired_t_interval(per, base).to_dict(),
        "versus_novice": paired_t_interval(per, novice).to_dict(),
    }


def arm_name(rule: str, variant: str) -> str:
    """'Q1' for the default learner, 'Q1+focops' for a variant."""
    return rule if variant == "default" else f"{rule}+{variant}"


def sweep_arms(product: ProductSettings, variants: Sequence[str]) -> list[tuple[str, str]]:
    """(rule, learner variant) pairs: every rule with the default, every variant with Q1."""
    return [(r, "default") for r in product.rules] + [("Q1", v) for v in variants]


def seed_score(record: dict[str, Any], arm: str, budget: int) -> float:
    """One seed's score of an arm at a budget: the mean over its training and held-out ICs."""
    b = record["arms"][arm]["budgets"][str(budget)]
    return float(np.mean([*b["final"], *b["heldout"]]))


def analyse(
    records: list[dict[str, Any]], product: ProductSettings, variants: Sequence[str]
) -> dict[str, Any]:
    """Per arm and budget the per-seed scores and paired intervals; the choice."""
    top = max(product.label_budgets)
    arms = list(records[0]["arms"])
    table: dict[str, Any] = {}
    novice = [float(np.mean([*r["novice"]["final"], *r["novice"]["heldout"]])) for r in records]
    for arm in arms:
        table[arm] = {}
        for b in product.label_budgets:
            per = [seed_score(r, arm, b) for r in records]
            row: dict[str, Any] = {
                "per_seed": per,
                "mean": float(np.mean(per)),
                "labels": [r["arms"][arm]["budgets"][str(b)]["labels"] for r in records],
                "versus_novice": paired_t_interval(per, novice).to_dict(),
            }
            if arm != "Q1" and "Q1" in arms:
                q1 = [seed_score(r, "Q1", b) for r in records]
                row["versus_Q1"] = paired_t_interval(per, q1).to_dict()
            table[arm][str(b)] = row
    rule = "Q1"
    best = -np.inf
    for r in ("Q2", "Q3"):
        if r in table:
            row = table[r][str(top)]
            if row["versus_Q1"]["ci95"][0] > 0 and row["mean"] > best:
                rule, best = r, row["mean"]
    learner = "default"
    best = -np.inf
    for v in variants:
        name = arm_name("Q1", v)
        if name in table:
            row = table[name][str(top)]
            if row["versus_Q1"]["ci95"][0] > 0 and row["mean"] > best:
                learner, best = v, row["mean"]
    method, cfg = ablation_config(learner)
    return {
        "label_scaling": label_scaling(records, product, novice),
        "seeds": [r["seed"] for r in records],
        "budgets": list(product.label_budgets),
        "novice": {"per_seed": novice, "mean": float(np.mean(novice))},
        "table": table,
        "choice": {
            "query_rule": rule,
            "label_budget": top,
            "min_gap": product.min_gap,
            "learner_variant": learner,
            "method": method,
            "retrain": {
                k: cfg.to_dict()[k]
                for k in (
                    "epochs",
                    "steps_per_epoch",
                    "lr",
                    "q_focops",
                    "q_mirror",
                    "q_anchor_weight",
                )
            },
        },
        "rule_of_choice": "a rule other than Q1 only if its paired t-interval against Q1 at "
        "the largest budget lies above zero; a learner variant only if its paired interval "
        "against the default learner (Q1) lies above zero",
    }


def run(
    seeds: Sequence[int],
    novice: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
    variants: Sequence[str],
    workers: int,
) -> list[dict[str, Any]]:
    """Every seed's arms (one task per (seed, arm) pair would share no HITL data; one per
    seed keeps the per-seed collection once)."""
    check_reserved(seeds)
    arms = sweep_arms(product, variants)
    tasks = [(s, [a]) for s in seeds for a in arms]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker) as pool:
        futs = [pool.submit(_seed_task, s, novice, settings, product, a) for s, a in tasks]
        parts = [f.result() for f in futs]
    by_seed: dict[int, dict[str, Any]] = {}
    for p in parts:
        rec = by_seed.setdefault(p["seed"], {"seed": p["seed"], "novice": p["novice"], "arms": {}})
        rec["arms"].update(p["arms"])
    return [by_seed[s] for s in seeds]


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, refuse unreserved seeds, run, write product_sweep.json."""
    p = argparse.ArgumentParser(prog="python -m bench.paper.product_sweep")
    p.add_argument("--seeds", default="190-194", help="first-last, reserved seeds only")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--novice", type=Path, default=None)
    p.add_argument("--out", type=Path, default=PAPER_RESULTS)
    ns = p.parse_args(argv)
    try:
        seeds = parse_reserved_seeds(ns.seeds)
        variants = [v for v in ns.variants.split(",") if v]
        for v in variants:
            ablation_config(v)
    except (ValueError, SweepSeedError) as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    from core.model import novice as shipped

    novice = ns.novice or shipped.novice_path()
    settings = quick_settings() if ns.quick else ProtocolSettings()
    settings = replace(settings, online=None)
    product = quick_product_settings() if ns.quick else ProductSettings()
    t0 = time.perf_counter()
    records = run(seeds, novice, settings, product, variants, ns.workers)
    out = analyse(records, product, variants)
    out["records"] = records
    out["quick"] = ns.quick
    out["settings"] = product.to_dict()
    ns.out.mkdir(parents=True, exist_ok=True)
    (ns.out / PRODUCT_SWEEP_FILE).write_text(json.dumps(out, sort_keys=True, indent=1) + "\n")
    print(json.dumps(out["choice"], indent=1))
    for arm, rows in out["table"].items():
        print(arm, {b: round(r["mean"], 2) for b, r in rows.items()})
    if out["label_scaling"]:
        ls = out["label_scaling"]
        print(f"label scaling: {ls['budget']} labels {ls['mean']:.2f} vs {ls['base_mean']:.2f}")
    print(f"wall {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
