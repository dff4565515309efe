"""Entry point of the paper protocol: ``python -m bench.paper`` / ``spar bench paper``.

Validates every argument before any work starts (exit code 2 with a message, no
traceback), runs the protocol over the seeds on a pool of worker processes with a
progress bar, and writes results.json, report.md, the PNG figures and timing.json.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import pickle
import resource
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from bench.paper.analysis import build_results
from bench.paper.eval_noise import read_eval_noise
from bench.paper.figures import write_figures, write_sweep_figure
from bench.paper.method_runs import run_ceilings, run_method
from bench.paper.motion_recall import read_motion_recall
from bench.paper.online import run_online
from bench.paper.product import ProductSettings, quick_product_settings
from bench.paper.product_analysis import analyse_product
from bench.paper.product_report import render_product
from bench.paper.product_run import collect_product, n_product_tasks, submit_product
from bench.paper.product_sweep import read_product_sweep
from bench.paper.protocol import (
    OVERSEER_MODELS,
    PRODUCT_DEFAULT,
    HitlData,
    ProtocolSettings,
    collect_hitl,
    extra_eval,
    methods_for,
    quick_settings,
)
from bench.paper.report import render_report
from bench.paper.results_files import read_record
from bench.paper.run_args import REPO_ROOT, RunArgs, UsageError, build_parser, validate
from bench.paper.run_notes import INTERVALS, NOTES, PAPER_REFERENCE
from bench.paper.seeding import RESERVED_SEEDS
from bench.paper.solo_flights import evaluate_novice, run_overseer_alone
from bench.paper.sweep import (
    SWEEP_FILE,
    analyse_sweep,
    best_budgets,
    best_config,
    run_sweep,
    sweep_grid,
)
from core.learn import Method, RetrainConfig, product_default_record


def _init_worker() -> None:
    # One thread per process: the 2 cores are shared by workers, and fixed threading
    # keeps float reductions in the same order on every run.
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


class _Inline:
    """A one-process stand-in for the pool (``--workers 1``): runs each call at submit."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        fut.set_result(fn(*args))
        return fut


def _wait(futures: Sequence[Future[Any]], bar: tqdm) -> list[Any]:
    out = []
    for fut in futures:
        out.append(fut.result())
        bar.update(1)
    return out


def _novice_record(path: Path) -> dict[str, Any]:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        shown = str(path.resolve().relative_to(REPO_ROOT))
    except ValueError:
        shown = path.name  # outside the checkout: the hash identifies it
    return {"path": shown, "sha256": digest}


Records = dict[str, list[dict[str, Any]]]  # overseer model -> per-seed flat records


def run_protocol(
    args: RunArgs,
    settings: ProtocolSettings,
    retrain_config: RetrainConfig,
    best: Mapping[str, RetrainConfig] | None = None,
    product_out: dict[str, Any] | None = None,
) -> tuple[
    dict[str, list[dict[str, Any]]], dict[str, list[dict[str, Any]]], list[Any], dict[str, float]
]:
    """Per overseer model, every reported seed's and every further seed's flat record
    (ordered by seed); the online records; the wall time of each phase. ``best`` maps a
    paper method to its best swept config where that is not the literal one: the first
    overseer model's reported seeds also run it there (``methods_at_best``). With
    ``product_out`` the product protocol (``bench.paper.product_run``) runs on the same
    pool and its records land in ``product_out["records"]``."""
    models = settings.overseer_models
    product = quick_product_settings() if args.quick else ProductSettings()
    further_methods = [PRODUCT_DEFAULT]
    at_best = {m: c for m, c in (best or {}).items() if m in args.methods}
    n_tasks = (
        len(at_best) * len(args.seeds)
        + sum(len(methods_for(m, args.methods, settings)) + 3 for m in models) * len(args.seeds)
        + len(args.seeds)
        + len(settings.further_overseer_models) * len(args.further_seeds) * 3
        + (len(args.seeds) if args.online else 0)
        + (
            n_product_tasks(args.seeds, args.further_seeds, product)
            if product_out is not None
            else 0
        )
    )
    timing: dict[str, float] = {}
    ctx = multiprocessing.get_context("spawn")  # no forked torch state in the workers
    pool: Any = (
        _Inline()
        if args.workers == 1
        else ProcessPoolExecutor(args.workers, mp_context=ctx, initializer=_init_worker)
    )
    jobs = [(s, m, True) for s in args.seeds for m in models]
    jobs += [(s, m, False) for s in args.further_seeds for m in settings.further_overseer_models]
    try:
        with tqdm(total=n_tasks, desc="paper protocol", unit="task", file=sys.stderr) as bar:
            t0 = time.perf_counter()
            hitl_futs = [
                pool.submit(collect_hitl, s, args.novice, settings, m, main) for s, m, main in jobs
            ]
            online_futs = (
                [
                    pool.submit(run_online, s, args.novice, settings, retrain_config)
                    for s in args.seeds
                ]
                if args.online and settings.online is not None
                else []
            )
            product_futs = (
                submit_product(
                    pool.submit, args.seeds, args.further_seeds, args.novice, settings, product
                )
                if product_out is not None
                else None
            )
            hitl: list[HitlData] = _wait(hitl_futs, bar)
            timing["hitl_s"] = time.perf_counter() - t0
            novice_futs = [pool.submit(evaluate_novice, h, args.novice, settings) for h in hitl]
            method_futs = [
                [
                    pool.submit(run_method, h, m, args.novice, settings, retrain_config)
                    for m in (
                        methods_for(model, args.methods, settings) if main else further_methods
                    )
                ]
                for h, (_, model, main) in zip(hitl, jobs, strict=True)
            ]
            best_futs = [
                {
                    m: pool.submit(run_method, h, m, args.novice, settings, cfg, False)
                    for m, cfg in at_best.items()
                }
                if main and model == models[0]
                else {}
                for h, (_, model, main) in zip(hitl, jobs, strict=True)
            ]
            # The overseer alone is the same search for every model: once per seed.
            first_of_seed = {s: h for h, (s, _, main) in zip(hitl, jobs, strict=True) if main}
            alone_futs = {
                s: pool.submit(run_overseer_alone, h, settings)
                for s, h in reversed(list(first_of_seed.items()))
            }
            alone = {s: _wait([f], bar)[0] for s, f in sorted(alone_futs.items())}
            ceiling_futs = [
                pool.submit(run_ceilings, h, args.novice, settings, alone[s]) if main else None
                for h, (s, _, main) in zip(hitl, jobs, strict=True)
            ]
            novice = _wait(novice_futs, bar)
            methods = [_wait(futs, bar) for futs in method_futs]
            bests = [dict(zip(fs, _wait(list(fs.values()), bar), strict=True)) for fs in best_futs]
            ceilings = [_wait([f], bar)[0] if f is not None else None for f in ceiling_futs]
            online = _wait(online_futs, bar)
            if product_out is not None and product_futs is not None:
                product_out["records"] = collect_product(product_futs, lambda: bar.update(1))
                product_out["settings"] = product.to_dict()
            timing["total_protocol_s"] = time.perf_counter() - t0
    finally:
        if isinstance(pool, ProcessPoolExecutor):
            pool.shutdown(cancel_futures=True)
    main_records: dict[str, list[dict[str, Any]]] = {m: [] for m in models}
    further_records: dict[str, list[dict[str, Any]]] = {
        m: [] for m in settings.further_overseer_models
    }
    retrain_seconds: dict[str, float] = {}
    for k, (h, (seed, model, main)) in enumerate(zip(hitl, jobs, strict=True)):
        names = methods_for(model, args.methods, settings) if main else further_methods
        per_method = {}
        for m, res in zip(names, methods[k], strict=True):
            key = f"retrain_{m}_s"
            retrain_seconds[key] = retrain_seconds.get(key, 0.0) + res.pop("retrain_seconds")
            per_method[m] = res
        for m, res in bests[k].items():
            key = f"retrain_{m}_at_best_s"
            retrain_seconds[key] = retrain_seconds.get(key, 0.0) + res.pop("retrain_seconds")
            res.pop("reward_estimates", None)  # the literal run's SPAR-H series are the figures
        est = per_method.get(Method.SPAR_H.value, {}).pop("reward_estimates", None)
        record = {
            "seed": seed,
            "overseer_model": model,
            "river_seed": h.river_seed,
            "ic_seeds": h.ic_seeds,
            "ics": [{"x": ic.x, "y": ic.y, "z": ic.z, "yaw": ic.yaw} for ic in h.ics],
            "heldout_river_seed": h.heldout_river_seed,
            "heldout_ic_seeds": h.heldout_ic_seeds,
            "hitl": {"episodes": h.table, "overall": _overall(h)},
            "novice": novice[k]["ics"],
            "novice_episodes": novice[k]["ics_episodes"],
            "novice_heldout": novice[k]["heldout"],
            "heldout_episodes": extra_eval(settings).eval_episodes,
            "methods": per_method,
            "methods_at_best": bests[k],
            "ceilings": ceilings[k],
            "reward_estimates": est,
        }
        (main_records if main else further_records)[model].append(record)
    timing.update(retrain_seconds)
    return main_records, further_records, online, timing


def _overall(h: HitlData) -> dict[str, Any]:
    b = h.buffer
    return {
        "steps": b.n_steps,
        "interventions": b.n_interventions,
        "intervention_rate": b.intervention_rate,
        "preferences": b.n_preferences,
        "excluded_steps": sum(s.excluded for s in b.steps()),
        "approved_label_agreement": h.approved_label_agreement,
    }


def read_sweep(out: Path) -> dict[str, Any] | None:
    """The sweep record the protocol reads its best budgets from (``read_record``; None:
    no run at best budgets)."""
    return read_record(out, SWEEP_FILE)


def write_outputs(results: dict[str, Any], out: Path) -> dict[str, str]:
    """results.json (sorted keys), the figures and report.md in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, sort_keys=True, indent=1) + "\n")
    figures = write_figures(results, out)
    report = render_report(results, figures) + render_product(results.get("product"))
    (out / "report.md").write_text(report)
    return figures


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, validate, run, write; returns the process exit code."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        args = validate(ns)
    except UsageError as e:
        parser.print_usage(sys.stderr)
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 2
    _init_worker()
    settings = quick_settings() if args.quick else ProtocolSettings()
    settings = replace(
        settings,
        eval_greedy=args.eval_greedy,
        eval_episodes=args.eval_episodes or settings.eval_episodes,
        online=settings.online if args.online else None,
        overseer_mistake_rate=args.overseer_mistake_rate,
        overseer_mistake_kind=args.overseer_mistake_kind,
    )
    if args.overseer_models != OVERSEER_MODELS:
        keep = args.overseer_models
        settings = replace(
            settings,
            overseer_models=keep,
            further_overseer_models=tuple(m for m in settings.further_overseer_models if m in keep),
            online=replace(
                settings.online,
                overseer_models=tuple(m for m in settings.online.overseer_models if m in keep),
            )
            if settings.online
            else None,
        )
    retrain_config = RetrainConfig()
    t0 = time.perf_counter()
    if args.sweep:
        return _main_sweep(args, settings, t0)
    sweep = read_sweep(args.out)
    budgets = best_budgets(sweep, args.methods, retrain_config)
    product_out: dict[str, Any] = {}
    if args.from_raw is not None:
        records, further, online, timing = pickle.loads(args.from_raw.read_bytes())[:4]
        product_out = (pickle.loads(args.from_raw.read_bytes())[4:] or [{}])[0]
    else:
        best = {m: best_config(b, retrain_config) for m, b in budgets.items() if not b["literal"]}
        records, further, online, timing = run_protocol(
            args, settings, retrain_config, best, product_out
        )
        if args.save_raw is not None:  # before the analysis: a failing render loses no run
            args.save_raw.write_bytes(pickle.dumps((records, further, online, timing, product_out)))
    config = {
        "seeds": args.seeds,
        "further_seeds": args.further_seeds,
        "reserved_seeds": [RESERVED_SEEDS.start, RESERVED_SEEDS.stop - 1],
        "methods": args.methods,
        "quick": args.quick,
        "novice": _novice_record(args.novice),
        "settings": settings.to_dict(),
        "retrain": retrain_config.to_dict(),
        "product_default": product_default_record(),
        "best_budgets": budgets,
        "eval_policy": "greedy" if args.eval_greedy else "sample",
        "online_window": settings.online.window if settings.online else 0,
        "intervals": INTERVALS,
        "paper_reference": PAPER_REFERENCE,
        "notes": NOTES,
    }
    results = build_results(records, args.methods, config, further, online, sweep)
    if product_out.get("records"):
        results["product"] = analyse_product(
            product_out["records"],
            product_out["settings"],
            records,
            results["online"],
            read_product_sweep(args.out),
            read_eval_noise(args.out),
            read_motion_recall(args.out),
        )
    write_outputs(results, args.out)
    if args.from_raw is not None:  # a re-render: the timing is the saved run's
        (args.out / "timing.json").write_text(json.dumps(timing, sort_keys=True, indent=1) + "\n")
        _print_summary(results, timing, args.out)
        return 0
    timing["wall_s"] = time.perf_counter() - t0
    timing["workers"] = float(args.workers)
    # CPU seconds of this process and its finished workers: on a shared machine the wall
    # time says little; cpu_s / workers is the wall time on that many idle cores.
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    timing["cpu_s"] = own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    (args.out / "timing.json").write_text(json.dumps(timing, sort_keys=True, indent=1) + "\n")
    if args.save_raw is not None:  # saved with the finished timing, which a re-render keeps
        args.save_raw.write_bytes(pickle.dumps((records, further, online, timing, product_out)))
    _print_summary(results, timing, args.out)
    return 0


def _main_sweep(args: RunArgs, settings: ProtocolSettings, t0: float) -> int:
    grid = sweep_grid(args.quick)
    raw = run_sweep(args.seeds, args.methods, args.novice, settings, grid, args.workers)
    if args.save_raw is not None:  # the raw points, to re-analyse without rerunning
        args.save_raw.write_bytes(pickle.dumps(raw))
    sweep = analyse_sweep(raw, args.methods, grid, args.seeds)
    sweep["wall_s"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / SWEEP_FILE).write_text(json.dumps(sweep, sort_keys=True, indent=1) + "\n")
    write_sweep_figure(sweep, args.out)
    for m in args.methods:
        best = sweep["best"][m]
        print(f"  {m:10s} best {best['label']}: {best['mean']:.2f}")
    print(f"product default choice: {sweep['choice']}; wall time {sweep['wall_s']:.1f} s")
    return 0


def _print_summary(results: dict[str, Any], timing: dict[str, float], out: Path) -> None:
    for model, group in results["by_overseer"].items():
        t1 = group["table1"]["first_seed"]["overall"]
        print(
            f"[{model}] HITL data (seed {group['table1']['first_seed']['seed']}): "
            f"{t1['steps']} steps, {t1['interventions']} interventions, "
            f"{100 * t1['intervention_rate']:.2f} %"
        )
        print("  final checkpoint (mean, std over ICs, CI95 over seeds):")
        for m in [*group["ranking"], "novice"]:
            f = group["final"][m]
            lo, hi = f["ci95"]
            print(f"    {m:10s} {f['mean']:8.2f} {f['std']:8.2f}  [{lo:.2f}, {hi:.2f}]")
        for c in group["claims"]:
            print(f"    claim: {c['claim']}: {c['verdict']} ({c['evidence']})")
    for a in results["acceptance"]:
        print(f"  acceptance: {a['criterion']}: {a['verdict']} ({a['evidence']})")
    print(f"wall time {timing['wall_s']:.1f} s; wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
