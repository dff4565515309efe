"""The product protocol on its own: ``python -m bench.paper.product_main``.

The same tasks ``spar bench paper`` runs for the product protocol (``product_run``), and
the online scenario's novice and product-default-with-queries arms, without the paper's
seven methods: for a machine that cannot afford the whole benchmark. It refuses the
reserved seeds (nothing reported is chosen on), reads ``product_sweep.json`` for the
choice check and, when ``--paper-results`` names a ``results.json`` of the same seeds,
the overseer-alone ceiling of those ICs. Writes ``product_results.json`` and
``product_report.md`` (and ``product_timing.json``) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from bench.paper.eval_noise import read_eval_noise
from bench.paper.motion_recall import read_motion_recall
from bench.paper.online import fly_sorties, sortie_starts
from bench.paper.product import ProductSettings, quick_product_settings
from bench.paper.product_analysis import analyse_product
from bench.paper.product_report import render_product
from bench.paper.product_run import collect_product, submit_product
from bench.paper.product_sweep import read_product_sweep
from bench.paper.protocol import ProtocolSettings, quick_settings
from bench.paper.results_files import PAPER_RESULTS
from bench.paper.seeding import RESERVED_SEEDS, online_river_seed, stream_seed
from core.learn import RetrainConfig, product_default
from core.learn.product_default import product_default_queries
from core.model.checkpoint import load_checkpoint
from core.sim import RiverConfig, RiverEnv


def _init_worker() -> None:
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


def run_online_product(seed: int, novice_path: Path, settings: ProtocolSettings) -> dict[str, Any]:
    """The online scenario's novice and product-default-with-queries arms on one seed."""
    assert settings.online is not None
    torch.manual_seed(stream_seed(seed, "online"))
    o = settings.online
    env = RiverEnv(
        RiverConfig(
            preset=settings.preset, river_seed=online_river_seed(seed), max_steps=o.sortie_steps
        )
    )
    starts = sortie_starts(env.river, o.n_sorties)
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    method, config = product_default()
    arms = {
        "novice": fly_sorties(
            seed,
            env,
            novice,
            starts,
            method=None,
            settings=settings,
            retrain_config=RetrainConfig(),
        ),
        "default_queries": fly_sorties(
            seed,
            env,
            novice,
            starts,
            method=method.value,
            settings=settings,
            retrain_config=config,
            queries=product_default_queries(),
        ),
    }
    for arm in arms.values():
        for s in arm["sorties"]:
            s.pop("xy", None)
    return {"seed": seed, "overseers": {"conservative": arms}}


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, refuse reserved seeds, run, write."""
    p = argparse.ArgumentParser(prog="python -m bench.paper.product_main")
    p.add_argument("--seeds", default="0-4", help="reported seeds first-last")
    p.add_argument("--further-seeds", default="5-9", help="further seeds first-last ('' none)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--no-online", action="store_true")
    p.add_argument("--paper-results", type=Path, default=None)
    p.add_argument("--out", type=Path, default=PAPER_RESULTS)
    ns = p.parse_args(argv)

    def seeds_of(text: str) -> list[int]:
        if not text:
            return []
        first, _, last = text.partition("-")
        return list(range(int(first), int(last or first) + 1))

    try:
        seeds, further = seeds_of(ns.seeds), seeds_of(ns.further_seeds)
    except ValueError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    if any(s in RESERVED_SEEDS for s in [*seeds, *further]) or not seeds:
        print(f"{p.prog}: error: reported seeds must avoid {RESERVED_SEEDS}", file=sys.stderr)
        return 2
    from core.model import novice as shipped

    novice = shipped.novice_path()
    settings = quick_settings() if ns.quick else ProtocolSettings()
    if ns.no_online:
        settings = replace(settings, online=None)
    product = quick_product_settings() if ns.quick else ProductSettings()
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(ns.workers, mp_context=ctx, initializer=_init_worker) as pool:
        online_futs = (
            [pool.submit(run_online_product, s, novice, settings) for s in seeds]
            if settings.online is not None
            else []
        )
        futs = submit_product(pool.submit, seeds, further, novice, settings, product)
        records = collect_product(futs, lambda: None)
        online_recs = [f.result() for f in online_futs]
    wall = time.perf_counter() - t0
    main_records = None
    if ns.paper_results is not None and ns.paper_results.is_file():
        paper = json.loads(ns.paper_results.read_text())
        group = paper["by_overseer"].get(product.overseer_model, {})
        main_records = {product.overseer_model: group.get("seeds", [])}
    sweep = read_product_sweep(ns.out)
    online = {"per_seed": online_recs} if online_recs else None
    noise = read_eval_noise(ns.out)
    recall = read_motion_recall(ns.out)
    result = analyse_product(records, product.to_dict(), main_records, online, sweep, noise, recall)
    result["online"] = online
    result["records"] = records
    result["config"] = {"seeds": seeds, "further_seeds": further, "quick": ns.quick}
    ns.out.mkdir(parents=True, exist_ok=True)
    (ns.out / "product_results.json").write_text(
        json.dumps(result, sort_keys=True, indent=1) + "\n"
    )
    (ns.out / "product_report.md").write_text(render_product(result))
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    cpu = own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    timing = {"wall_s": wall, "cpu_s": cpu, "workers": ns.workers}
    (ns.out / "product_timing.json").write_text(json.dumps(timing, indent=1) + "\n")
    for a in result["acceptance"]:
        print(f"{a['verdict']}: {a['criterion']}: {a['evidence']}")
    print(f"wall {wall:.1f} s, cpu {cpu:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
