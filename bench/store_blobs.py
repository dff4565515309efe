"""What the bytes a step and a checkpoint leave cost the store (``bench/store.py`` runs it).

Frames (issue 20 §2): the recording server keeps each step's RGB and mask PNGs on its own
disk (``storage.frames.FrameStore``) and serves them; the alternative, the same PNGs in
PostgreSQL beside the step, is measured too (a scratch table in the bench's cluster), so
the choice is read off figures: bytes per step, write ms per step, and the WAL bytes per
step every replica and backup of the database would carry.

Checkpoints: a real checkpoint's bytes stored in ``checkpoint_blobs`` and loaded back the
way the product does (one query, sha256 checked, parsed): ms per store and per load.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import Engine, text

from bench.reporting import machine_context
from core.model.checkpoint import CheckpointMeta, checkpoint_bytes, load_checkpoint
from core.model.novice import novice_path
from core.runner.sim_vehicle import SimVehicle
from core.sim import RiverConfig, RiverEnv
from server.checkpoint_files import load_registered
from storage.checkpoint_blobs import read_checkpoint_bytes
from storage.checkpoints import get_checkpoint, register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.frames import FrameStore, encode_mask_png, encode_rgb_png
from storage.migrate import upgrade

STORED_FRAME_WIDTH = 320  # server.settings: stored_frame_width's default
FORWARD = (1, 1, 0, 1)  # no vertical, no yaw, forward, no lateral
N_FRAME_STEPS = 300
N_CHECKPOINTS = 20


def recorded_pngs(n: int, seed: int = 3) -> list[tuple[bytes, bytes]]:
    """(RGB, mask) PNGs of ``n`` simulated steps, as the console's store sink encodes them."""
    env = RiverEnv(RiverConfig(preset="medium", river_seed=seed))
    vehicle = SimVehicle(env)
    ic = 0
    frame = vehicle.start(ic_seed=ic)
    out: list[tuple[bytes, bytes]] = []
    while len(out) < n:
        mask = ((np.asarray(frame.truth_mask) >= 0.5) * 255).astype(np.uint8)
        out.append((encode_rgb_png(frame.rgb_at(STORED_FRAME_WIDTH)), encode_mask_png(mask)))
        if vehicle.execute(FORWARD).done:
            ic += 1
            frame = vehicle.start(ic_seed=ic)
        else:
            frame = vehicle.read()
    return out


def frames_local(pngs: list[tuple[bytes, bytes]], repeats: int) -> list[float]:
    """ms per step of writing both PNGs to a fresh FrameStore (fsynced, as recorded)."""
    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="spar-bench-frames-") as tmp:
            store = FrameStore(Path(tmp))
            start = time.perf_counter()
            for pair in pngs:
                store.put_pngs(list(pair))
            runs.append((time.perf_counter() - start) * 1000 / len(pngs))
    return runs


def frames_in_postgres(url: str, pngs: list[tuple[bytes, bytes]], repeats: int) -> dict[str, Any]:
    """ms and WAL bytes per step of the same PNGs in PostgreSQL, one transaction per step."""
    engine = make_engine(url)
    runs, wal = [], []
    try:
        with engine.begin() as conn:
            conn.execute(text("CREATE TABLE bench_frames (sha text PRIMARY KEY, png bytea)"))
        for r in range(repeats):
            with engine.connect() as conn:
                before = conn.execute(text("SELECT pg_current_wal_lsn()")).scalar_one()
            start = time.perf_counter()
            for i, (rgb, mask) in enumerate(pngs):
                with engine.begin() as conn:
                    conn.execute(
                        text("INSERT INTO bench_frames VALUES (:a, :b), (:c, :d)"),
                        {"a": f"{r}-{i}-rgb", "b": rgb, "c": f"{r}-{i}-mask", "d": mask},
                    )
            runs.append((time.perf_counter() - start) * 1000 / len(pngs))
            with engine.connect() as conn:
                moved = conn.execute(
                    text("SELECT pg_wal_lsn_diff(pg_current_wal_lsn(), :b)"), {"b": before}
                ).scalar_one()
            wal.append(float(moved) / len(pngs))
    finally:
        engine.dispose()
    return {"runs_ms": runs, "wal_bytes_per_step": statistics.median(wal)}


def checkpoint_round_trips(url: str, n: int) -> dict[str, Any]:
    """A real checkpoint's size, and ms to store it (register_candidate) and load it back."""
    engine: Engine = make_engine(url)
    try:
        upgrade(engine)
        sessions = make_sessionmaker(engine)
        net, _ = load_checkpoint(novice_path())
        blobs = [checkpoint_bytes(net, CheckpointMeta(method=f"bench-{i}")) for i in range(n)]
        store_ms: list[float] = []
        read_ms: list[float] = []
        load_ms: list[float] = []
        ids: list[int] = []
        with sessions() as s:
            for i, (data, sha) in enumerate(blobs):
                start = time.perf_counter()
                row = register_candidate(s, method=f"bench-{i}", config={}, sha256=sha, data=data)
                store_ms.append((time.perf_counter() - start) * 1000)
                ids.append(row.id)
        for checkpoint_id in ids:
            with sessions() as s:  # a fresh session, as a sortie, the watcher or a worker
                row = get_checkpoint(s, checkpoint_id)
                start = time.perf_counter()
                read_checkpoint_bytes(s, row)  # the bytes, sha256-checked
                read_ms.append((time.perf_counter() - start) * 1000)
            with sessions() as s:
                row = get_checkpoint(s, checkpoint_id)
                start = time.perf_counter()
                load_registered(s, row)  # the same read, then parsed into a net
                load_ms.append((time.perf_counter() - start) * 1000)
    finally:
        engine.dispose()
    return {
        "bytes": len(blobs[0][0]),
        "store_ms": round(statistics.median(store_ms), 3),
        "read_ms": round(statistics.median(read_ms), 3),
        "load_ms": round(statistics.median(load_ms), 3),
        "store_ms_runs": [round(v, 3) for v in store_ms],
        "read_ms_runs": [round(v, 3) for v in read_ms],
        "load_ms_runs": [round(v, 3) for v in load_ms],
    }


def measure(pg_url: str, pg_scratch_url: str, sqlite_url: str, repeats: int) -> dict[str, Any]:
    """Frames (local disk vs PostgreSQL) and checkpoint blobs (SQLite, PostgreSQL)."""
    pngs = recorded_pngs(N_FRAME_STEPS)
    rgb_b = statistics.mean(len(r) for r, _ in pngs)
    mask_b = statistics.mean(len(m) for _, m in pngs)
    local = frames_local(pngs, repeats)
    in_pg = frames_in_postgres(pg_scratch_url, pngs, repeats)
    return {
        "frames": {
            "decision": "each server keeps the frames it records on its own disk and serves"
            " them; annotators reach them through that server (no shared disk, none in the"
            " database). The files are written behind the step's commit, off the decision ->"
            " command path (server.sorties.store_sink); in the database every step's PNGs"
            " would go through the one shared WAL that all servers' durable steps need",
            "bytes_per_step": round(rgb_b + mask_b, 1),
            "rgb_png_bytes_per_step": round(rgb_b, 1),
            "mask_png_bytes_per_step": round(mask_b, 1),
            "local_write_ms_per_step": round(statistics.median(local), 3),
            "alternative_postgres_write_ms_per_step": round(statistics.median(in_pg["runs_ms"]), 3),
            "alternative_postgres_wal_bytes_per_step": round(in_pg["wal_bytes_per_step"], 1),
            "runs_local_ms": [round(v, 3) for v in local],
            "runs_postgres_ms": [round(v, 3) for v in in_pg["runs_ms"]],
            "steps": N_FRAME_STEPS,
            "rgb_width": STORED_FRAME_WIDTH,
            "machine": machine_context(),  # read at the end of these runs
            "source": "simulated river (medium, seed 3), flying forward, PNGs as the store sink"
            " encodes them; durable writes (fsync) in both",
        },
        "checkpoint_blob": {
            "postgresql": checkpoint_round_trips(pg_url, N_CHECKPOINTS),
            "sqlite": checkpoint_round_trips(sqlite_url, N_CHECKPOINTS),
            "column": {"sqlite": "BLOB", "postgresql": "BYTEA"},
            "read": "one SELECT of the blob, the sha256 of its payload checked against the"
            " registry (storage.checkpoint_blobs.read_checkpoint_bytes)",
            "load": "the read, then parsed into a net (server.checkpoint_files.load_registered)",
            "checkpoints": N_CHECKPOINTS,
            "machine": machine_context(),  # read at the end of these runs
        },
    }
