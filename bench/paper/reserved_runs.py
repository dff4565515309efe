"""What the reserved-seed diagnostics share: their command line, inputs and worker pool.

``bench.paper.eval_noise`` and ``bench.paper.motion_recall`` each fly the product default on
protocol seeds reserved for choosing, one task per seed, and write one record beside the
other results. The parts that must not drift apart between them live here: the arguments
(``--seeds`` reserved only, ``--episodes``, ``--workers``, ``--quick``, ``--novice``,
``--out``), the protocol and product settings a run flies, and the pool whose workers run
one thread with deterministic kernels (the same seed flies the same flights whatever runs
beside it).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from bench.paper.product import ProductSettings, quick_product_settings
from bench.paper.product_sweep import SweepSeedError, check_reserved, parse_reserved_seeds
from bench.paper.protocol import ProtocolSettings, quick_settings
from bench.paper.results_files import PAPER_RESULTS


@dataclass(frozen=True)
class ReservedRun:
    """A parsed command line: the seeds (reserved, checked) and what the run flies."""

    seeds: list[int]
    episodes: int
    workers: int
    quick: bool
    novice: Path
    out: Path
    settings: ProtocolSettings
    product: ProductSettings

    def records(self, task: Callable[..., dict[str, Any]]) -> list[dict[str, Any]]:
        """``task(seed, novice, settings, product, episodes)`` per seed (``run_per_seed``)."""
        return run_per_seed(
            task, self.seeds, self.workers, self.novice, self.settings, self.product, self.episodes
        )


def reserved_parser(prog: str, episodes: int, episodes_help: str) -> argparse.ArgumentParser:
    """The shared arguments; ``episodes`` is the default of ``--episodes``."""
    p = argparse.ArgumentParser(prog=prog)
    p.add_argument("--seeds", default="190-199", help="first-last, reserved seeds only")
    p.add_argument("--episodes", type=int, default=episodes, help=episodes_help)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--novice", type=Path, default=None)
    p.add_argument("--out", type=Path, default=PAPER_RESULTS)
    return p


def reserved_run(ns: argparse.Namespace, min_episodes: int = 1, min_seeds: int = 1) -> ReservedRun:
    """The run a parsed command line asks for; ``ValueError`` (``SweepSeedError`` for an
    unreserved seed) with the reason when it cannot be flown."""
    seeds = parse_reserved_seeds(ns.seeds)
    if len(seeds) < min_seeds:
        raise ValueError(f"--seeds needs at least {min_seeds} seeds, got {seeds}")
    if ns.episodes < min_episodes:
        raise ValueError(f"--episodes must be >= {min_episodes}, got {ns.episodes}")
    if ns.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {ns.workers}")
    # Both checked before any flight: a run of minutes must not fail at its first or last step.
    if ns.novice is not None and not ns.novice.is_file():
        raise ValueError(f"--novice {ns.novice} is not a checkpoint file")
    if ns.out.exists() and not ns.out.is_dir():
        raise ValueError(f"--out {ns.out} is a file, not a directory for the record")
    from core.model import novice as shipped

    return ReservedRun(
        seeds=seeds,
        episodes=ns.episodes,
        workers=ns.workers,
        quick=ns.quick,
        novice=ns.novice or shipped.novice_path(),
        out=ns.out,
        settings=replace(quick_settings() if ns.quick else ProtocolSettings(), online=None),
        product=quick_product_settings() if ns.quick else ProductSettings(),
    )


def parse_reserved_run(
    p: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    min_episodes: int = 1,
    min_seeds: int = 1,
) -> ReservedRun | None:
    """``reserved_run`` of ``argv``, or None after printing the reason (exit status 2)."""
    try:
        return reserved_run(p.parse_args(argv), min_episodes, min_seeds)
    except (ValueError, SweepSeedError) as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return None


def init_worker() -> None:
    """One thread and deterministic kernels in every worker."""
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


def run_per_seed(
    task: Callable[..., dict[str, Any]], seeds: Sequence[int], workers: int, *args: Any
) -> list[dict[str, Any]]:
    """``task(seed, *args)`` for every (reserved) seed on ``workers`` spawned processes, in
    seed order."""
    check_reserved(seeds)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_worker) as pool:
        futs = [pool.submit(task, s, *args) for s in seeds]
        return [f.result() for f in futs]
