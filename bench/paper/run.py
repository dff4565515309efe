"""Entry point of the paper protocol: ``python -m bench.paper`` / ``spar bench paper``.

Validates every argument before any work starts (exit code 2 with a message, no
traceback), runs the protocol over the seeds on a pool of worker processes with a
progress bar, and writes results.json, report.md, the PNG figures and timing.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import pickle
import resource
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from bench.paper.analysis import build_results
from bench.paper.eval_noise import read_eval_noise
from bench.paper.figures import write_figures, write_sweep_figure
from bench.paper.method_runs import run_ceilings, run_method
from bench.paper.online import run_online
from bench.paper.product import ProductSettings, quick_product_settings
from bench.paper.product_analysis import analyse_product
from bench.paper.product_report import render_product
from bench.paper.product_run import collect_product, n_product_tasks, submit_product
from bench.paper.product_sweep import read_product_sweep
from bench.paper.protocol import (
    DEFAULT_MISTAKE_KIND,
    MISTAKE_KINDS,
    OVERSEER_MODELS,
    PRODUCT_DEFAULT,
    HitlData,
    MistakeKind,
    OverseerModel,
    ProtocolSettings,
    collect_hitl,
    extra_eval,
    methods_for,
    quick_settings,
)
from bench.paper.report import render_report
from bench.paper.results_files import PAPER_RESULTS, read_record
from bench.paper.seeding import MAX_SEEDS, RESERVED_SEEDS
from bench.paper.solo_flights import evaluate_novice, run_overseer_alone
from bench.paper.sweep import (
    SWEEP_FILE,
    analyse_sweep,
    best_budgets,
    best_config,
    run_sweep,
    sweep_grid,
)
from core.learn import Method, RetrainConfig, UnknownMethodError, product_default_record
from core.model.checkpoint import CheckpointError, load_checkpoint

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = PAPER_RESULTS

NOTES = [
    "Evaluation flies the plain policy without the overseer. The paper does not say "
    "whether evaluation samples or takes the greedy action; we sample (default "
    "`--eval-policy sample`), from seeded generators per (seed, IC, repeat) that are the "
    "same for every method and the novice, so differences come from the weights only.",
    "The paper flies one evaluation episode per (checkpoint, IC); we average "
    "`eval_episodes` sampled episodes (see settings) so that one sampling draw does not "
    "decide a comparison. The same number for every method and the novice.",
    "Seeds: seed s flies river 100 + s of the evaluation range (the novice was pretrained "
    "on the disjoint training range); its five ICs, HITL sampling and evaluation streams "
    "are derived from s by a stable hash. The online scenario flies river 600 + s.",
    "Cp_i is retrained from Cp_{i-1} (the novice for Cp0) on the cumulative buffer of "
    "episodes 0..i; the paper's seven methods share the `retrain` config of the setup "
    "table, the product default keeps its own (`product_default`).",
    "Episode and sortie limits are the environment's (MaxStepReached at `max_steps`, "
    "Idle after 40 steps without a new segment).",
    "The online scenario's 'long river' is a 600 m medium-preset river, more than one "
    "battery-limited sortie (`sortie_steps` steps of at most 1 m) can cover; the sorties "
    "start at five evenly spaced points along its first 85 %, so consecutive sorties fly "
    "consecutive stretches, as the field sorties flew consecutive stretches of the Wabash.",
    "Beyond the paper's two evaluations, the held-out ICs, the sample-efficiency cuts "
    "and the behaviour-cloning ceilings average `extra_eval_episodes` sampled episodes per "
    "IC (see settings), the first of the same seeded streams; the overseer alone is "
    "deterministic and flies one episode per IC.",
    "The attentive overseer model overrides a safe proposal whose search score is more "
    "than one segment's worth below its best action (`core/overseer/attentive.py`); the "
    "margin was fixed before any run, not tuned.",
    "A retrain whose loss turns non-finite keeps the incoming weights (the product's "
    "validation gate would refuse the candidate); the report counts such retrains.",
]


# Numbers of the paper that the report compares against, with where they come from.
PAPER_REFERENCE: dict[str, Any] = {
    "field_second_half_rate_below": 0.23,
    "field_second_half_rate_source": "paper, Results, field experiment: the moving-average "
    "intervention rate stays below 0.23 in the second half of the flight",
}


# How every interval of the report is computed (bench.paper.stats), recorded with it.
INTERVALS = "Student t 95 %: one-sample on a mean over seeds, paired on per-seed differences"


class UsageError(Exception):
    """A command-line argument that cannot be used; the message says why."""


@dataclass(frozen=True)
class RunArgs:
    """The validated command line."""

    seeds: list[int]
    methods: list[str]
    novice: Path
    out: Path
    quick: bool
    workers: int
    eval_greedy: bool
    eval_episodes: int | None
    online: bool
    overseer_mistake_rate: float = 0.0
    overseer_mistake_kind: MistakeKind = DEFAULT_MISTAKE_KIND
    further_seeds: list[int] = field(default_factory=list)
    sweep: bool = False
    save_raw: Path | None = None
    from_raw: Path | None = None
    overseer_models: tuple[OverseerModel, ...] = OVERSEER_MODELS


def default_novice_path() -> Path:
    """The shipped novice checkpoint (core/model/novice/novice.pt)."""
    try:
        from core.model import novice  # the product package that ships the weights
    except ImportError as e:
        raise UsageError(f"no shipped novice checkpoint ({e}); pass --novice PATH") from None
    return novice.novice_path()


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser (``--help`` documents every option)."""
    p = argparse.ArgumentParser(
        prog="spar bench paper",
        description=(
            "Run the SPAR-H paper's simulated protocol: HITL data from the novice and the "
            "scripted overseer, sequential retraining of every method, the two "
            "evaluations, the reward-estimate figures, the online scenario; over several "
            "seeds. Writes report.md, results.json and PNG figures."
        ),
    )
    p.add_argument("--seeds", type=int, default=5, help="number of independent seeds (>= 1)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first..first+N-1")
    p.add_argument(
        "--methods",
        default=",".join(m.value for m in Method),
        help="comma-separated methods; 'default' is the product default "
        f"({PRODUCT_DEFAULT}) (default: the paper's seven and the product default)",
    )
    p.add_argument(
        "--further-seeds",
        type=int,
        default=None,
        help="seeds after the reported ones on which only the novice and the product "
        "default run, a check that no choice used (default 5; 1 with --quick)",
    )
    p.add_argument(
        "--overseer-models",
        default=",".join(OVERSEER_MODELS),
        help="comma-separated overseer models that decide the HITL data "
        f"(default: {','.join(OVERSEER_MODELS)})",
    )
    p.add_argument(
        "--save-raw",
        type=Path,
        default=None,
        metavar="PATH",
        help="also pickle the raw per-seed records to PATH (to re-render with --from-raw)",
    )
    p.add_argument(
        "--from-raw",
        type=Path,
        default=None,
        metavar="PATH",
        help="skip the protocol: analyse and render the records saved by --save-raw",
    )
    p.add_argument(
        "--sweep",
        action="store_true",
        help="instead of the protocol: the update-budget sweep of every method on the "
        f"seeds reserved for choosing ({RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1}); "
        f"writes {SWEEP_FILE} and sweep.png into --out",
    )
    p.add_argument("--novice", type=Path, default=None, help="novice checkpoint (default: shipped)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    p.add_argument("--quick", action="store_true", help="1 seed, short episodes (smoke test)")
    p.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes"
    )
    p.add_argument(
        "--eval-policy",
        choices=("sample", "greedy"),
        default="sample",
        help="evaluation action choice (seeded either way)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="sampled episodes per (checkpoint, IC), averaged (default 2; 1 with --quick)",
    )
    p.add_argument("--no-online", action="store_true", help="skip the online scenario")
    p.add_argument(
        "--overseer-mistake-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="probability in [0, 1] that the scripted overseer errs on a needed "
        "intervention, in the HITL data and the online scenario (default 0: near-perfect)",
    )
    p.add_argument(
        "--overseer-mistake-kind",
        choices=MISTAKE_KINDS,
        default=DEFAULT_MISTAKE_KIND,
        help="what a mistake is: miss the intervention, override with a random action, "
        f"or either at random (default {DEFAULT_MISTAKE_KIND})",
    )
    return p


def parse_methods(text: str) -> list[str]:
    """Canonical method names from a comma-separated list, in order, without repeats."""
    names: list[str] = []
    for part in text.split(","):
        if not part.strip():
            continue
        if part.strip().lower() == "default":
            part = PRODUCT_DEFAULT
        try:
            name = Method.parse(part).value
        except UnknownMethodError as e:
            raise UsageError(str(e)) from None
        if name not in names:
            names.append(name)
    if not names:
        raise UsageError("--methods is empty; give at least one method")
    return names


def _caller_path(path: Path) -> Path:
    # `spar bench paper` runs us inside the checkout; a relative path typed by the user
    # means their own directory, which the CLI passes in SPAR_CALLER_CWD.
    base = os.environ.get("SPAR_CALLER_CWD")
    return path if path.is_absolute() or not base else Path(base) / path


def validate(ns: argparse.Namespace) -> RunArgs:
    """Check every argument before any work starts; ``UsageError`` says what is wrong."""
    if ns.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {ns.seeds}")
    n_seeds = 1 if ns.quick else ns.seeds  # --quick is one seed by definition
    first = RESERVED_SEEDS.start if ns.sweep and ns.first_seed == 0 else ns.first_seed
    n_further = 0 if ns.sweep else (ns.further_seeds if ns.further_seeds is not None else 5)
    if ns.quick and ns.further_seeds is None and not ns.sweep:
        n_further = 1
    if n_further < 0:
        raise UsageError(f"--further-seeds must be >= 0, got {n_further}")
    if first < 0 or first + n_seeds + n_further > MAX_SEEDS:
        raise UsageError(
            f"seeds must lie in [0, {MAX_SEEDS}), got {first}..{first + n_seeds + n_further - 1}"
        )
    all_seeds = range(first, first + n_seeds + n_further)
    if ns.sweep:
        if any(s not in RESERVED_SEEDS for s in all_seeds):
            raise UsageError(
                f"--sweep runs on the reserved seeds {RESERVED_SEEDS.start}.."
                f"{RESERVED_SEEDS.stop - 1} only, got {all_seeds.start}..{all_seeds.stop - 1}"
            )
    elif any(s in RESERVED_SEEDS for s in all_seeds):
        raise UsageError(
            f"seeds {RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1} are reserved for choosing "
            f"(--sweep); a reported run cannot use them, got {all_seeds.start}.."
            f"{all_seeds.stop - 1}"
        )
    if ns.eval_episodes is not None and ns.eval_episodes < 1:
        raise UsageError(f"--eval-episodes must be >= 1, got {ns.eval_episodes}")
    if ns.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {ns.workers}")
    rate = ns.overseer_mistake_rate
    if not (math.isfinite(rate) and 0.0 <= rate <= 1.0):
        raise UsageError(f"--overseer-mistake-rate must be in [0, 1], got {rate}")
    if ns.overseer_mistake_kind not in MISTAKE_KINDS:  # argparse checks it; callers may not
        raise UsageError(
            f"--overseer-mistake-kind must be one of {', '.join(MISTAKE_KINDS)}, "
            f"got {ns.overseer_mistake_kind!r}"
        )
    methods = parse_methods(ns.methods)
    named = tuple(dict.fromkeys(m.strip() for m in ns.overseer_models.split(",") if m.strip()))
    known: dict[str, OverseerModel] = {m: m for m in OVERSEER_MODELS}
    if not named or any(m not in known for m in named):
        raise UsageError(
            f"--overseer-models must name some of {', '.join(OVERSEER_MODELS)}, got "
            f"{ns.overseer_models!r}"
        )
    models = tuple(known[m] for m in named)  # in the order given
    novice = _caller_path(ns.novice) if ns.novice is not None else default_novice_path()
    out = _caller_path(ns.out)
    if not novice.is_file():
        raise UsageError(f"novice checkpoint not found: {novice}")
    try:
        load_checkpoint(novice)
    except CheckpointError as e:
        raise UsageError(f"novice checkpoint unusable: {e}") from None
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    if ns.from_raw is not None and not _caller_path(ns.from_raw).is_file():
        raise UsageError(f"--from-raw {ns.from_raw} is not a file")
    return RunArgs(
        seeds=list(range(first, first + n_seeds)),
        further_seeds=list(range(first + n_seeds, first + n_seeds + n_further)),
        sweep=ns.sweep,
        save_raw=_caller_path(ns.save_raw) if ns.save_raw else None,
        from_raw=_caller_path(ns.from_raw) if ns.from_raw else None,
        overseer_models=models,
        methods=methods,
        novice=novice,
        out=out,
        quick=ns.quick,
        workers=ns.workers,
        eval_greedy=ns.eval_policy == "greedy",
        eval_episodes=ns.eval_episodes,
        online=not ns.no_online,
        overseer_mistake_rate=float(rate),
        overseer_mistake_kind=ns.overseer_mistake_kind,
    )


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
