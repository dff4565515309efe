"""Preference-store write throughput: `python bench/store.py`.

Measures steps per second through ``SortieRecorder`` (the runner's write path, full
validation, a realistic step: grid, 12 branch probabilities, pose, rewards; no frames):

- ``sqlite_durable_steps_per_s``: one committed transaction per step, SQLite WAL with
  synchronous=FULL (the default: a returned step survives a power cut);
- ``sqlite_batched_steps_per_s``: ``record_steps`` with 100 steps per transaction;
- ``sqlite_normal_steps_per_s`` (reference): as durable, synchronous=NORMAL, so the
  cost of the per-commit fsync can be read off;
- ``postgres_durable_steps_per_s``: one transaction per step on a throwaway PostgreSQL
  cluster with fsync and synchronous_commit on.

Beside them (``bench/store_blobs.py``): what a step's frames cost on the recording
server's disk and what they would cost in PostgreSQL (``frames``), and a checkpoint's
bytes stored and loaded through the database (``checkpoint_blob``).

Each figure is the median of several runs (the machine is shared); every run is saved
too. Prints the figures and writes ``bench/results/store.json``; ``--blobs-only`` runs
only the frames and checkpoint measurements and replaces those keys (each section records
the machine's load when it was measured).
Budget (ARCHITECTURE.md): sqlite_durable_steps_per_s >= 1000.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import Engine

from bench.reporting import machine_context, write_results
from bench.store_blobs import measure as measure_blobs
from storage.db import SqliteSync, make_engine, make_sessionmaker
from storage.fleet import get_or_create_vehicle
from storage.migrate import upgrade
from storage.recorder import Pose, SortieRecorder, StepRecord
from storage.testing.pg_cluster import PostgresCluster

RESULTS = Path(__file__).resolve().parent / "results" / "store.json"
N_DURABLE = 1000
N_BATCHED = 5000
REPEATS = 7
BATCH = 100
BUDGET_SQLITE_DURABLE = 1000.0


def _steps(n: int, seed: int = 0) -> list[StepRecord]:
    rng = np.random.default_rng(seed)
    out = []
    for t in range(n):
        agent = tuple(int(v) for v in rng.integers(0, 3, 4))
        human = tuple(int(v) for v in rng.integers(0, 3, 4)) if t % 6 == 0 else None
        out.append(
            StepRecord(
                t=t,
                obs=rng.integers(0, 2, 256).astype(np.uint8),
                agent_action=agent,
                human_action=human,
                executed_action=human or agent,
                intervened=human is not None,
                branch_probs=rng.dirichlet(np.ones(3), size=4).reshape(-1),
                agent_logp=float(-rng.random() * 4),
                true_reward=float(t % 5 == 0),
                estimated_reward=float(rng.normal()),
                pose=Pose(*(float(v) for v in rng.normal(size=4))),
                decision_latency_ms=float(rng.random() * 200),
            )
        )
    return out


def _prepare(url: str, synchronous: SqliteSync) -> tuple[Engine, int]:
    engine = make_engine(url, sqlite_synchronous=synchronous)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        vehicle_id = get_or_create_vehicle(session, name="bench").id
    return engine, vehicle_id


def _median_rate(
    url: str,
    n: int,
    write: Callable[[SortieRecorder, int, list[StepRecord]], None],
    *,
    synchronous: SqliteSync = "FULL",
) -> tuple[float, list[float]]:
    """Steps/s of ``write`` over REPEATS fresh sorties: the median and every run.

    The machine is shared, so one run can land on a busy moment; the median of several
    short runs is the steadier figure, and the runs are saved beside it.
    """
    engine, vehicle_id = _prepare(url, synchronous)
    recorder = SortieRecorder(engine)
    steps = _steps(n)
    warm = recorder.start_sortie(vehicle_id=vehicle_id)
    recorder.record_step(warm, steps[0])  # warm-up: connection, statement caches
    rates = []
    for _ in range(REPEATS):
        sortie = recorder.start_sortie(vehicle_id=vehicle_id)
        start = time.perf_counter()
        write(recorder, sortie, steps)
        rates.append(n / (time.perf_counter() - start))
    engine.dispose()
    return statistics.median(rates), [round(r, 1) for r in rates]


def _one_per_transaction(recorder: SortieRecorder, sortie: int, steps: list[StepRecord]) -> None:
    for step in steps:
        recorder.record_step(sortie, step)


def _batched(recorder: SortieRecorder, sortie: int, steps: list[StepRecord]) -> None:
    for i in range(0, len(steps), BATCH):
        recorder.record_steps(sortie, steps[i : i + BATCH])


def _blobs(cluster: PostgresCluster) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="spar-bench-blobs-") as tmp:
        return measure_blobs(
            cluster.create_database("bench_ckpt"),
            cluster.create_database("bench_frames"),
            f"sqlite:///{tmp}/blobs.db",
            REPEATS,
        )


def _print_blobs(results: dict[str, Any]) -> None:
    frames = results["frames"]
    print(
        f"frames: {frames['bytes_per_step']:.0f} B/step; local disk"
        f" {frames['local_write_ms_per_step']:.3f} ms/step; in PostgreSQL (not chosen)"
        f" {frames['alternative_postgres_write_ms_per_step']:.3f} ms/step,"
        f" {frames['alternative_postgres_wal_bytes_per_step']:.0f} WAL B/step"
    )
    for dialect in ("postgresql", "sqlite"):
        blob = results["checkpoint_blob"][dialect]
        print(
            f"checkpoint blob ({dialect}): {blob['bytes']} B, store {blob['store_ms']:.2f} ms,"
            f" read+check {blob['read_ms']:.2f} ms, load {blob['load_ms']:.2f} ms"
        )


def blobs_only() -> dict[str, Any]:
    """Measure frames and checkpoint blobs only; replace their keys in the JSON."""
    results: dict[str, Any] = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    with PostgresCluster(durable=True) as cluster:
        results.update(_blobs(cluster))
    _print_blobs(results)
    write_results(RESULTS, results)
    return results


def main() -> dict[str, Any]:
    """Run the three measurements, print them and write the JSON."""
    with tempfile.TemporaryDirectory(prefix="spar-bench-store-") as tmp:
        sqlite_durable, sqlite_durable_runs = _median_rate(
            f"sqlite:///{tmp}/durable.db", N_DURABLE, _one_per_transaction
        )
        sqlite_normal, sqlite_normal_runs = _median_rate(
            f"sqlite:///{tmp}/normal.db", N_DURABLE, _one_per_transaction, synchronous="NORMAL"
        )
        sqlite_batched, sqlite_batched_runs = _median_rate(
            f"sqlite:///{tmp}/batched.db", N_BATCHED, _batched
        )
    with PostgresCluster(durable=True) as cluster:
        postgres_durable, postgres_durable_runs = _median_rate(
            cluster.create_database("bench"), N_DURABLE, _one_per_transaction
        )
        blobs = _blobs(cluster)
    results = {
        "sqlite_durable_steps_per_s": round(sqlite_durable, 1),
        "sqlite_batched_steps_per_s": round(sqlite_batched, 1),
        "sqlite_normal_steps_per_s": round(sqlite_normal, 1),
        "postgres_durable_steps_per_s": round(postgres_durable, 1),
        "budget_sqlite_durable_steps_per_s": BUDGET_SQLITE_DURABLE,
        "sqlite_durable_within_budget": sqlite_durable >= BUDGET_SQLITE_DURABLE,
        "settings": {
            "sqlite": "journal_mode=WAL, synchronous=FULL, one transaction per step",
            "sqlite_normal": "as durable but synchronous=NORMAL (survives a process crash,"
            " not a power cut): the fsync-free reference",
            "sqlite_batch_size": BATCH,
            "postgres": "PostgreSQL 15, fsync=on, synchronous_commit=on, TCP loopback",
            "steps_per_run_durable": N_DURABLE,
            "steps_per_run_batched": N_BATCHED,
            "runs": REPEATS,
            "figure": "median over runs",
            "frames": "not included (PNG encoding is the runner's cost, measured apart)",
        },
        "runs_steps_per_s": {
            "sqlite_durable": sqlite_durable_runs,
            "sqlite_batched": sqlite_batched_runs,
            "sqlite_normal": sqlite_normal_runs,
            "postgres_durable": postgres_durable_runs,
        },
        **blobs,
        "machine": machine_context(),  # read at the end of the runs
    }
    for key in ("sqlite_durable", "sqlite_batched", "sqlite_normal", "postgres_durable"):
        print(f"{key:>18}: {results[f'{key}_steps_per_s']:>9.1f} steps/s")
    _print_blobs(results)
    verdict = "within" if results["sqlite_durable_within_budget"] else "OVER"
    print(f"budget sqlite_durable >= {BUDGET_SQLITE_DURABLE:.0f} steps/s: {verdict}")
    write_results(RESULTS, results)
    return results


if __name__ == "__main__":
    blobs_only() if "--blobs-only" in sys.argv[1:] else main()
