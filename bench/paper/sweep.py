"""The update-budget sweep (``spar bench paper --sweep``): the diagnosis of issue 9.

Every method is retrained through the protocol (Cp0..Cp4 on the cumulative buffer) with
each point of a coarse grid of update budgets, gradient steps per retrain (E x
``steps_per_epoch``) x learning rate, on the protocol seeds reserved for choosing
(``seeding.RESERVED_SEEDS``) and with the conservative overseer; Cp4 flies the five ICs.
Per point it records the final reward, the last retrain's policy preference accuracy
P(log pi(a^h) > log pi(a^a)) on D_pref and its KL to the incoming policy. Each method's
best budget is the grid point where its mean final reward over the reserved seeds is
highest (ties: the smaller budget, then the smaller lr); the protocol runs every paper
method at it beside its literal budget (``best_budgets``), and the product default's
choice is its best point when it was swept.

The grid stops at 500 gradient steps per retrain: a retrain chain (Cp0..Cp4 on a ~2,100
step buffer, one thread) costs about 6-20 CPU s at 500 steps for the paper's methods
(0.3-1.7 s at 10), and the protocol reruns each method whose best point is not its
literal one on every reported seed, which must fit the benchmark's 20 minutes.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from bench.paper.evaluations import PAPER_METHODS
from bench.paper.method_runs import run_sweep_point
from bench.paper.protocol import PRODUCT_DEFAULT, ProtocolSettings, collect_hitl
from bench.paper.solo_flights import evaluate_novice
from bench.paper.stats import summarise
from core.learn import RetrainConfig

SWEEP_FILE = "sweep.json"
SWEEP_EVAL_EPISODES = 2  # sampled episodes per IC in the sweep (the protocol flies 5)
GridPoint = tuple[str, int, float]  # label, steps_per_epoch, lr


def sweep_grid(quick: bool) -> list[GridPoint]:
    """(label, steps_per_epoch, lr) with E = 10: 10, 50, 200 or 500 gradient steps per
    retrain. 500 extends the grid past 200, where the best points of the first grid sat:
    a best point at the largest budget would say the grid stops short."""
    points = (
        [(1, 3e-4), (5, 3e-3)]
        if quick
        else [(spe, lr) for spe in (1, 5, 20, 50) for lr in (3e-4, 3e-3)]
    )
    return [(f"{10 * spe} steps, lr {lr:g}", spe, lr) for spe, lr in points]


def _config(point: GridPoint) -> RetrainConfig:
    _, spe, lr = point
    return replace(RetrainConfig(), steps_per_epoch=spe, lr=lr)


def _init_worker() -> None:
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


def run_sweep(
    seeds: Sequence[int],
    methods: Sequence[str],
    novice_path: Path,
    settings: ProtocolSettings,
    grid: Sequence[GridPoint],
    workers: int,
) -> dict[str, Any]:
    """Every (seed, method, grid point) of the sweep, and the novice per seed."""
    settings = replace(
        settings, eval_episodes=min(settings.eval_episodes, SWEEP_EVAL_EPISODES), online=None
    )
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max(1, workers), mp_context=ctx, initializer=_init_worker)
    n_tasks = len(seeds) * (2 + len(methods) * len(grid))
    try:
        with tqdm(total=n_tasks, desc="budget sweep", unit="task", file=sys.stderr) as bar:
            hitl_futs = [
                pool.submit(collect_hitl, s, novice_path, settings, "conservative", False)
                for s in seeds
            ]
            hitl = []
            for hf in hitl_futs:
                hitl.append(hf.result())
                bar.update(1)
            novice_futs = [pool.submit(evaluate_novice, h, novice_path, settings) for h in hitl]
            point_futs: list[tuple[int, str, str, Future[Any]]] = [
                (
                    h.seed,
                    m,
                    p[0],
                    pool.submit(run_sweep_point, h, m, novice_path, settings, _config(p)),
                )
                for h in hitl
                for m in methods
                for p in grid
            ]
            novice = []
            for nf in novice_futs:
                novice.append(nf.result()["ics"])
                bar.update(1)
            points = []
            for seed, m, label, f in point_futs:
                points.append({"seed": seed, "method": m, "label": label, **f.result()})
                bar.update(1)
    finally:
        pool.shutdown(cancel_futures=True)
    return {"novice": novice, "points": points, "eval_episodes": settings.eval_episodes}


def analyse_sweep(
    raw: dict[str, Any], methods: Sequence[str], grid: Sequence[GridPoint], seeds: Sequence[int]
) -> dict[str, Any]:
    """Per method and grid point: final reward (mean over seeds, CI95), accuracy, KL; the
    best point per method and the product default's choice."""
    table: dict[str, list[dict[str, Any]]] = {}
    for m in methods:
        rows = []
        for label, spe, lr in grid:
            pts = [p for p in raw["points"] if p["method"] == m and p["label"] == label]
            per_seed = [float(np.mean(p["final"])) for p in pts]
            accs = [p["policy_pref_acc"] for p in pts if p["policy_pref_acc"] is not None]
            kls = [p["kl"] for p in pts if p["kl"] is not None]
            summary = summarise(per_seed).to_dict()
            rows.append(
                {
                    "label": label,
                    "steps_per_epoch": spe,
                    "gradient_steps": 10 * spe,
                    "lr": lr,
                    "per_seed": per_seed,
                    "mean": summary["mean"],
                    "ci95": summary["ci95"],
                    "policy_pref_acc": float(np.mean(accs)) if accs else None,
                    "kl": float(np.mean(kls)) if kls else None,
                    "diverged": sum(p["diverged"] for p in pts),
                }
            )
        table[m] = rows
    best = {
        m: max(rows, key=lambda r: (r["mean"], -r["gradient_steps"], -r["lr"]))
        for m, rows in table.items()
    }
    novice = [float(np.mean(v)) for v in raw["novice"]]
    choice = None
    if PRODUCT_DEFAULT in best:
        b = best[PRODUCT_DEFAULT]
        choice = {"method": PRODUCT_DEFAULT, "steps_per_epoch": b["steps_per_epoch"], "lr": b["lr"]}
    return {
        "seeds": list(seeds),
        "methods": list(methods),
        "grid": [{"label": g[0], "steps_per_epoch": g[1], "lr": g[2]} for g in grid],
        "eval_episodes": raw["eval_episodes"],
        "novice": {"per_seed": novice, "mean": float(np.mean(novice))},
        "table": table,
        "best": best,
        "choice": choice,
    }


def best_budgets(
    sweep: Mapping[str, Any] | None, methods: Sequence[str], literal: RetrainConfig
) -> dict[str, dict[str, Any]]:
    """Per paper method of ``methods`` that the sweep covered: its best grid point, and
    whether that point is the literal config (the paper's methods share ``literal``)."""
    if not sweep:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        best = sweep.get("best", {}).get(m)
        if m not in PAPER_METHODS or best is None:
            continue
        spe, lr = int(best["steps_per_epoch"]), float(best["lr"])
        out[m] = {
            "label": best["label"],
            "steps_per_epoch": spe,
            "lr": lr,
            "gradient_steps": literal.epochs * spe,
            "sweep_mean": best["mean"],
            "literal": spe == literal.steps_per_epoch and lr == literal.lr,
        }
    return out


def best_config(budget: Mapping[str, Any], literal: RetrainConfig) -> RetrainConfig:
    """The literal config with a best budget's steps per epoch and learning rate."""
    return replace(literal, steps_per_epoch=int(budget["steps_per_epoch"]), lr=budget["lr"])
