"""Fleet: several consoles and workers on one PostgreSQL store: `python bench/fleet.py`.

Every figure comes from real processes (``bench.fleet_processes``) on a throwaway,
durable PostgreSQL cluster on this machine:

- ``sorties_at_10hz_by_processes`` (``{"1": n, "2": n, "4": n}``): 1, 2 and 4 `spar serve`
  processes, auto-mode sorties (the scripted overseer, every step recorded with its frames)
  spread evenly over them and raised until one cannot keep >= 9.5 steps/s at its 10 Hz pace
  (measured from the store: the steps each sortie recorded in the window). Beside it, per
  round: the steps held per process, durable steps/s in total, the p95 of the recorded
  step period. On 2 cores the bound is the CPU (every sortie renders, segments, encodes
  frames and runs its overseer's lookahead): more processes share the same two cores.
- ``promotion_to_all_swapped_s``: 2 servers with live sorties; a promotion through server
  A's REST route until every live sortie on both servers flies the new checkpoint (each
  polled through its owner), the worst of ``--promotions`` promotions.
- ``jobs_per_min_by_workers``: 1, 2 and 3 `spar worker` processes on a stream of small
  retrain jobs, from the first claim to the last finish.
- The chaos round: 2 servers, each with a gate-mode sortie whose overseer (a WebSocket
  client) approves every proposal and an auto-mode one a client watches, and 2 workers on
  a job stream; then `kill -9` of one server and
  one worker mid-run. A step is acknowledged when the server announces it flown (its
  ``step`` message, sent after the record is durable and the command issued; the
  ``decided`` reply to a decision only says that it won the step).
  ``chaos_lost_acknowledged_steps``: acknowledged steps missing from the store (0 is the
  promise). ``decision_to_ack_p95_ms``: a client's decision sent -> that step's
  announcement received (decision -> durable record -> command -> message), on loopback.
  Also: the surviving server's sorties' rate after the kill, how long until the dead
  server's sorties were ended by the survivor, and the jobs all finishing.

Prints the figures and writes ``bench/results/fleet.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
import sys
import tempfile
import threading
import time
from collections import defaultdict
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import func, select
from websockets.sync.client import connect

from bench.fleet_processes import LEASE_S, ServerProcess, start_servers
from bench.reporting import machine_context, write_results
from bench.worker_procs import SMALL_JOB_WORKER, spawn_worker
from core.model.checkpoint import CheckpointMeta, checkpoint_bytes, load_checkpoint
from core.model.novice import novice_path
from server.worker.requests import queue_retrain
from storage.checkpoints import register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.jobs import get_job
from storage.models import JobStatus, RetrainJob, Sortie, Step
from storage.testing.pg_cluster import PostgresCluster

RESULTS = Path(__file__).resolve().parent / "results" / "fleet.json"
HOLD_STEPS_PER_S = 9.5


def p95(values: list[float]) -> float | None:
    return float(np.percentile(values, 95)) if values else None


def _rates(sessions: Any, ids: list[int], start: datetime, end: datetime) -> dict[int, list[Any]]:
    with sessions() as s:
        rows = s.execute(
            select(Step.sortie_id, Step.recorded_at)
            .where(Step.sortie_id.in_(ids), Step.recorded_at >= start, Step.recorded_at <= end)
            .order_by(Step.sortie_id, Step.t)
        ).all()
    by: dict[int, list[Any]] = defaultdict(list)
    for sortie_id, at in rows:
        by[int(sortie_id)].append(at)
    return by


def capacity_trial(
    servers: list[ServerProcess], sessions: Any, per_server: int, seconds: float
) -> dict[str, Any]:
    """``per_server`` auto sorties on each server; each one's rate over ``seconds``."""
    owned: dict[int, list[int]] = {}
    for k, server in enumerate(servers):
        owned[k] = [
            server.create_sortie(mode="auto", step_hz=10, ic_seed=10 + i) for i in range(per_server)
        ]
        for sid in owned[k]:
            server.call("POST", f"/api/sorties/{sid}/start")
    time.sleep(2.0)  # past the first steps' warm-up
    start = datetime.now().astimezone()
    time.sleep(seconds)
    end = datetime.now().astimezone()
    for k, server in enumerate(servers):
        for sid in owned[k]:
            server.call("POST", f"/api/sorties/{sid}/stop")
    ids = [sid for group in owned.values() for sid in group]
    by = _rates(sessions, ids, start, end)
    window = (end - start).total_seconds()
    rates = {sid: len(by.get(sid, [])) / window for sid in ids}
    periods = [
        (b - a).total_seconds() * 1e3 for times in by.values() for a, b in itertools.pairwise(times)
    ]
    return {
        "processes": len(servers),
        "sorties": len(ids),
        "min_steps_per_s": round(min(rates.values()), 2),
        "durable_steps_per_s": round(sum(rates.values()), 1),
        "steps_per_s_by_process": [round(sum(rates[s] for s in owned[k]), 1) for k in owned],
        "step_period_p95_ms": round(p95(periods) or 0.0, 1),
        "ok": min(rates.values()) >= HOLD_STEPS_PER_S,
    }


def measure_capacity(
    db_url: str, root: Path, sessions: Any, processes: int, seconds: float, ladder: list[int]
) -> dict[str, Any]:
    servers = start_servers(db_url, root / f"capacity-{processes}", processes)
    trials, best = [], 0
    try:
        for per_server in ladder:
            result = capacity_trial(servers, sessions, per_server, seconds)
            trials.append(result)
            print(
                f"  {processes} process(es), {result['sorties']:>2} sorties: min"
                f" {result['min_steps_per_s']:.2f} steps/s, {result['durable_steps_per_s']}"
                f" durable steps/s, p95 period {result['step_period_p95_ms']} ms",
                flush=True,
            )
            if not result["ok"]:
                break
            best = result["sorties"]
    finally:
        for server in servers:
            server.stop()
    return {"sorties_at_10hz": best, "trials": trials}


def measure_promotion(
    db_url: str, root: Path, sessions: Any, promotions: int, per_server: int
) -> dict[str, Any]:
    """Promote through server A; until every live sortie on A and B flies it."""
    servers = start_servers(db_url, root / "promotion", 2)
    novice_file = novice_path()
    net, meta = load_checkpoint(novice_file)
    times: list[float] = []
    try:
        owned = []
        for server in servers:
            for i in range(per_server):
                sid = server.create_sortie(mode="auto", step_hz=10, ic_seed=40 + i)
                server.call("POST", f"/api/sorties/{sid}/start")
                owned.append((server, sid))
        time.sleep(2.0)
        for k in range(promotions):
            # A new checkpoint each time: the novice's weights, nudged so it is another file.
            with_noise = net
            for p in with_noise.parameters():
                p.data.add_(1e-6)
            data, sha = checkpoint_bytes(with_noise, CheckpointMeta(method="fleet-bench"))
            with sessions() as s:  # in the store: no server reads a file for it
                candidate = register_candidate(
                    s, method="fleet-bench", config={}, sha256=sha, data=data
                ).id
            started = time.monotonic()
            servers[0].call(
                "POST", f"/api/checkpoints/{candidate}/promote", json={"reason": "fleet bench"}
            )
            waiting = set(range(len(owned)))
            while waiting and time.monotonic() - started < 60:
                for i in list(waiting):
                    server, sid = owned[i]
                    seen = server.call("GET", f"/api/sorties/{sid}").json()
                    if seen["checkpoint_id"] == candidate or not seen["live"]:
                        waiting.discard(i)
                time.sleep(0.01)
            if waiting:
                raise RuntimeError(f"promotion {k} did not reach {len(waiting)} sortie(s)")
            times.append(time.monotonic() - started)
            print(f"  promotion {k}: all {len(owned)} sorties swapped in {times[-1]:.3f} s")
        for server, sid in owned:
            server.call("POST", f"/api/sorties/{sid}/stop")
    finally:
        for server in servers:
            server.stop()
        del meta
    return {
        "promotion_to_all_swapped_s": round(max(times), 3),
        "promotion_to_all_swapped_median_s": round(float(np.median(times)), 3),
        "promotion_sorties": 2 * per_server,
        "promotions": len(times),
    }


class Overseer(threading.Thread):
    """A WebSocket client approving every proposal of one sortie, logging each ack."""

    def __init__(self, server: ServerProcess, sortie_id: int, *, decides: bool) -> None:
        super().__init__(daemon=True)
        self.server, self.sortie_id, self.decides = server, sortie_id, decides
        self.acked: list[int] = []
        self.ack_ms: list[float] = []
        self.stop_flag = threading.Event()

    def run(self) -> None:
        ws_url = self.server.url.replace("http", "ws")
        url = f"{ws_url}/api/sorties/{self.sortie_id}/ws?token={self.server.token}"
        sent: dict[int, float] = {}
        try:
            with connect(url, max_size=None, open_timeout=30) as conn:
                while not self.stop_flag.is_set():
                    message = conn.recv(timeout=30)
                    if isinstance(message, bytes):
                        continue
                    event = json.loads(message)
                    if self.decides and event["type"] == "proposal" and event["t"] not in sent:
                        sent[event["t"]] = time.perf_counter()
                        conn.send(json.dumps({"type": "decide", "t": event["t"], "action": None}))
                    elif event["type"] == "step":
                        # The server announces a step once it flew it, which it does only
                        # after the record is durable: this is the acknowledgement. (The
                        # "decided" reply only says the decision won the step.)
                        self.acked.append(int(event["t"]))
                        if event["t"] in sent:
                            self.ack_ms.append((time.perf_counter() - sent[event["t"]]) * 1e3)
        except Exception:  # the server was killed, or the sortie ended: what was acked stays
            return


def _queue_jobs(sessions: Any, sortie_ids: list[int], n: int) -> list[int]:
    with sessions() as s:
        return [
            queue_retrain(
                s, sortie_ids=[sortie_ids[i % len(sortie_ids)]], hyperparams={"epochs": 2}
            ).id
            for i in range(n)
        ]


def _wait_jobs(sessions: Any, jobs: list[int], timeout_s: float) -> list[Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with sessions() as s:
            rows = [get_job(s, j) for j in jobs]
        if all(r.status in ("succeeded", "failed", "cancelled") for r in rows):
            return rows
        time.sleep(0.5)
    raise RuntimeError("jobs did not finish")


def _running_on(sessions: Any, worker: str, timeout_s: float) -> int | None:
    """The job ``worker`` is running, once it runs one (None if it ran none in time)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with sessions() as s:
            job = s.scalar(
                select(RetrainJob.id).where(
                    RetrainJob.worker == worker, RetrainJob.status == JobStatus.RUNNING
                )
            )
        if job is not None:
            return int(job)
        time.sleep(0.05)
    return None


def measure_jobs(
    db_url: str, root: Path, sessions: Any, train_on: list[int], jobs: int, workers: int
) -> dict[str, Any]:
    queued = _queue_jobs(sessions, train_on, jobs)
    procs = [
        spawn_worker(db_url, root / f"workers-{workers}" / f"w{i}", f"w{workers}-{i}",
                     *SMALL_JOB_WORKER, "--once")
        for i in range(workers)
    ]  # fmt: skip
    for proc in procs:
        _, err = proc.communicate(timeout=1800)
        if proc.returncode != 0:
            raise RuntimeError(err.decode()[-2000:])
    with sessions() as s:
        rows = [get_job(s, j) for j in queued]
    assert all(r.status == "succeeded" for r in rows), [(r.id, r.status, r.error) for r in rows]
    started = min(r.started_at for r in rows if r.started_at is not None)
    finished = max(r.finished_at for r in rows if r.finished_at is not None)
    window = (finished - started).total_seconds()
    rate = round(jobs / window * 60, 1)
    print(f"  {workers} worker(s): {jobs} jobs in {window:.1f} s = {rate} jobs/min", flush=True)
    return {"jobs": jobs, "window_s": round(window, 2), "jobs_per_min": rate}


def chaos_round(
    db_url: str, root: Path, sessions: Any, train_on: list[int], per_server: int, seconds: float
) -> dict[str, Any]:
    servers = start_servers(db_url, root / "chaos", 2)
    survivor, victim = servers
    overseers: list[Overseer] = []
    workers = [
        spawn_worker(db_url, root / "chaos" / f"worker-{i}", f"chaos-{i}", *SMALL_JOB_WORKER)
        for i in range(2)
    ]
    jobs = _queue_jobs(sessions, train_on, 12)
    try:
        for server in servers:
            for i in range(per_server):
                # Every other sortie in gate mode, its overseer approving each proposal (the
                # decision -> acknowledgement figure); the others in auto mode, which the
                # scripted overseer keeps flying through the window (the rate after the kill:
                # the novice approved blindly ends its flight within seconds).
                mode = "gate" if i % 2 == 0 else "auto"
                sid = server.create_sortie(mode=mode, preset="easy", step_hz=10, ic_seed=70 + i)
                overseer = Overseer(server, sid, decides=mode == "gate")
                overseer.start()
                time.sleep(0.5)  # the overseer is watching before the sortie starts
                server.call("POST", f"/api/sorties/{sid}/start")
                overseers.append(overseer)
        time.sleep(seconds / 2)
        before = datetime.now().astimezone()
        victim.kill()
        killed_at = time.monotonic()
        # The worker is killed holding a job (its lease then runs out and the job is
        # re-queued for the other), not between two.
        caught = _running_on(sessions, "chaos-1", timeout_s=120)
        workers[1].kill()
        workers[1].wait(timeout=30)
        time.sleep(seconds / 2)
        after = datetime.now().astimezone()
        survivors = [o.sortie_id for o in overseers if o.server is survivor]
        lost_ids = [o.sortie_id for o in overseers if o.server is victim]
        # The dead server's sorties: ended by the survivor once the lease ran out.
        ended_after: float | None = None
        while time.monotonic() - killed_at < LEASE_S * 4 + 30:
            with sessions() as s:
                open_ = s.scalars(
                    select(Sortie.id).where(Sortie.id.in_(lost_ids), Sortie.ended_at.is_(None))
                ).all()
            if not open_:  # when the store says they ended, not when this loop looked
                last = s.scalar(select(func.max(Sortie.ended_at)).where(Sortie.id.in_(lost_ids)))
                ended_after = (last - before).total_seconds() if last is not None else None
                break
            time.sleep(0.1)
        with sessions() as s:  # a survivor whose episode ended by itself says nothing
            flying = set(
                s.scalars(
                    select(Sortie.id).where(
                        Sortie.id.in_(survivors),
                        (Sortie.ended_at.is_(None)) | (Sortie.ended_at > after),
                    )
                ).all()
            )
        by = _rates(sessions, sorted(flying), before, after)
        window = (after - before).total_seconds()
        after_rates = [len(by.get(sid, [])) / window for sid in sorted(flying)]
        for o in overseers:
            o.stop_flag.set()
        for sid in flying:
            survivor.call("POST", f"/api/sorties/{sid}/stop")
        job_rows = _wait_jobs(sessions, jobs, 900)
    finally:
        for w in workers:
            if w.poll() is None:
                w.terminate()
                w.wait(timeout=60)
        for server in servers:
            server.stop()
    lost = 0
    with sessions() as s:
        for o in overseers:
            stored = set(s.scalars(select(Step.t).where(Step.sortie_id == o.sortie_id)).all())
            lost += len(set(o.acked) - stored)
    acked = sum(len(o.acked) for o in overseers)
    ack_ms = [ms for o in overseers for ms in o.ack_ms]
    return {
        "chaos_lost_acknowledged_steps": lost,
        "chaos_acknowledged_steps": acked,
        "decision_to_ack_p95_ms": round(p95(ack_ms) or 0.0, 2),
        "survivor_min_steps_per_s_after_kill": round(min(after_rates), 2) if after_rates else None,
        "survivor_sorties_flying_through_the_window": len(after_rates),
        "dead_server_sorties_ended_after_s": round(ended_after, 2) if ended_after else None,
        "lease_s": LEASE_S,
        "jobs_after_worker_kill": {
            "queued": len(job_rows),
            "succeeded": sum(r.status == "succeeded" for r in job_rows),
            "killed_worker_held_job": caught,
            "retried": sum(r.attempts > 1 for r in job_rows),
            "not_succeeded": [
                {"job": r.id, "status": r.status, "attempts": r.attempts, "error": r.error}
                for r in job_rows
                if r.status != "succeeded"
            ],
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short smoke run")
    parser.add_argument("--seconds", type=float, default=8.0, help="window per capacity trial")
    parser.add_argument("--promotions", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--only",
        choices=("capacity", "promotion", "jobs", "chaos"),
        help="one round only (a short capacity round first flies what the jobs train on)",
    )
    args = parser.parse_args(argv)
    seconds = 3.0 if args.quick else args.seconds
    ladders = (
        {1: [1, 2], 2: [1]}
        if args.quick
        else {1: [2, 4, 6, 8, 10, 12, 14], 2: [1, 2, 3, 4, 5, 6, 7], 4: [1, 2, 3, 4]}
    )
    root = Path(tempfile.mkdtemp(prefix="spar-bench-fleet-"))
    results: dict[str, Any] = {"context": machine_context(), "settings": vars(args) | {}}
    results["settings"] |= {"out": str(args.out), "seconds": seconds, "backend": "postgresql"}
    started = time.monotonic()
    try:
        with PostgresCluster(durable=True) as cluster:
            db_url = cluster.create_database("bench_fleet")
            sessions = make_sessionmaker(make_engine(db_url))
            capacity: dict[str, Any] = {}
            if args.only not in (None, "capacity"):
                ladders = {1: [2]}  # only the sorties the jobs train on
            for processes, ladder in ladders.items():
                print(f"capacity: {processes} server process(es)", flush=True)
                capacity[str(processes)] = measure_capacity(
                    db_url, root, sessions, processes, seconds, ladder
                )
            results["sorties_at_10hz_by_processes"] = {
                k: v["sorties_at_10hz"] for k, v in capacity.items()
            }
            results["capacity"] = capacity
            if args.only in (None, "promotion"):
                print("promotion across 2 servers", flush=True)
                results |= measure_promotion(
                    db_url, root, sessions, 1 if args.quick else args.promotions, 2
                )
            with sessions() as s:
                train_on = list(
                    s.scalars(
                        select(Step.sortie_id).where(Step.intervened.is_(True)).distinct()
                    ).all()
                )[:4]
            if args.only in (None, "jobs"):
                print("jobs by workers", flush=True)
                n_jobs = 2 if args.quick else 6
                results["jobs_per_min_by_workers"] = {
                    str(w): measure_jobs(db_url, root, sessions, train_on, n_jobs, w)[
                        "jobs_per_min"
                    ]
                    for w in ((1, 2) if args.quick else (1, 2, 3))
                }
            if args.only in (None, "chaos"):
                print("chaos: kill -9 of one server and one worker", flush=True)
                window = 6.0 if args.quick else 16.0
                results |= chaos_round(db_url, root, sessions, train_on, 2, window)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    results["wall_s"] = round(time.monotonic() - started, 1)
    shown = {k: v for k, v in results.items() if k not in ("context", "settings", "capacity")}
    print(json.dumps(shown, indent=2))
    write_results(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
