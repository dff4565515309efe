"""The online scenario with the gate: `python bench/online_gate.py` -> results/online_gate.json.

The issue's flight, through the console as deployed: an auto-mode sortie on river 11
(medium preset, IC 0; the scripted overseer decides at the console's 10 Hz), 500 steps,
online mode every 10 steps (POST /api/sorties/{id}/online), one `spar worker` process on
the console's SQLite store with the product's full gate and intervention floor, the
server's hot-swap watcher delivering each promotion to the sortie.

It counts the checkpoints online mode promoted and checks, for each, that its stored
paired gate evidence says "not worse": every simulated check passed at the look where the
gate stopped (no one-sided paired drop of reward or coverage below the level, no excess of
safety-violation endings, both means at or above the relative floors), and that two
promotions' trigger steps are at least ``promote_every`` apart unless the later one was
decisively better. Every online job is listed with its trigger step, verdict and the
gate's cost; beside them the fast path's updates (``server.online_fast``: candidates
fast-checked and swapped into this sortie only, never promoted by it).
"""

from __future__ import annotations

import argparse
import itertools
import secrets
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.reporting import machine_context, write_results
from bench.worker_procs import REPO, spawn_worker, stop_worker, wait_ready
from server.embedded import LiveServer, live_server
from storage.settings import default_sqlite_url

RESULTS = REPO / "bench" / "results" / "online_gate.json"
TERMINAL = {"succeeded", "failed", "cancelled"}


def fly(server: LiveServer, token: str, args: argparse.Namespace) -> dict[str, Any]:
    """Create, switch online on, start and follow the sortie until it ends."""
    with server.client(token) as c:
        created = c.post(
            "/api/sorties",
            json={
                "preset": "medium",
                "river_seed": args.river,
                "ic_seed": args.ic,
                "mode": "auto",
                "step_hz": args.step_hz,
            },
        )
        created.raise_for_status()
        sid = int(created.json()["id"])
        on = c.post(f"/api/sorties/{sid}/online", json={"enabled": True, "every": args.every})
        on.raise_for_status()
        c.post(f"/api/sorties/{sid}/start").raise_for_status()
        t0 = time.monotonic()
        while True:
            now = c.get(f"/api/sorties/{sid}").json()
            if now["state"] == "ended" or now["steps"] >= args.max_steps:
                break
            if time.monotonic() - t0 > args.max_steps / args.step_hz * 4 + 60:
                raise RuntimeError(f"sortie {sid} did not finish: {now}")
            time.sleep(0.5)
        if now["state"] != "ended":
            c.post(f"/api/sorties/{sid}/stop")
        flown_s = time.monotonic() - t0
        # The sortie has ended (GET .../online answers 404 now): its retrainer still knows.
        retrainer = server.state.online_retrainers[sid]
        jobs = list(retrainer.jobs)
        deadline = time.monotonic() + args.settle_s
        while True:  # the last online job may still be gating: let it finish
            states = [c.get(f"/api/jobs/{j}").json()["status"] for j in jobs]
            if all(s in TERMINAL for s in states) or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        final = c.get(f"/api/sorties/{sid}").json()
        steps = c.get(f"/api/sorties/{sid}/steps", params={"limit": 1000}).json()["items"]
    return {
        "sortie": sid,
        "flown_s": round(flown_s, 1),
        "steps": final["steps"],
        "interventions": final["interventions"],
        "end_reason": final["end_reason"],
        "episode_reward": final["episode_reward"],
        "jobs": jobs,
        "triggered_at": {int(k): v for k, v in retrainer.triggered_at.items()},
        "promote_every": retrainer.promote_every,
        "checkpoints_flown": sorted({s["checkpoint_id"] for s in steps}),
        # The fast path's candidates fly this sortie only; promotion stays the gate's.
        "fast_updates": [
            {k: u.to_dict()[k] for k in ("t", "passed", "failures", "offered", "checkpoint_id")}
            for u in retrainer.fast_updates
            if u.skipped is None
        ],
    }


def evidence(report: dict[str, Any]) -> dict[str, Any]:
    """What a stored gate report says at the look where the gate stopped."""
    sim = report.get("simulated") or {}
    look = (sim.get("looks") or [{}])[-1]
    checks = {c["name"]: c["passed"] for c in report.get("checks", [])}
    simulated = {k: v for k, v in checks.items() if k.startswith("simulated_")}
    return {
        "passed": report.get("passed"),
        "decisive": report.get("decisive"),
        "decision": sim.get("decision"),
        "episodes": sim.get("episodes"),
        "stopped_at_look": sim.get("stopped_at_look"),
        "simulated_checks": simulated,
        "reward": {
            k: (look.get("reward") or {}).get(k)
            for k in ("candidate_mean", "reference_mean", "mean_difference", "p_worse")
        },
        "coverage_p_worse": (look.get("coverage") or {}).get("p_worse"),
        "safety": {
            k: (look.get("safety") or {}).get(k)
            for k in ("candidate_violations", "reference_violations", "p_worse")
        },
        "floors": sim.get("floors"),
        "power": (sim.get("power") or {}).get("power"),
        "seconds": (report.get("settings") or {}).get("seconds"),
        "not_worse": bool(report.get("passed")) and len(simulated) == 3 and all(simulated.values()),
    }


def collect(server: LiveServer, token: str, flight: dict[str, Any]) -> dict[str, Any]:
    """Every online job of the flight, the promotions and whether each was 'not worse'."""
    rows = []
    with server.client(token) as c:
        for job_id in flight["jobs"]:
            job = c.get(f"/api/jobs/{job_id}").json()
            detail = job.get("detail") or {}
            row: dict[str, Any] = {
                "job": job_id,
                "trigger_step": flight["triggered_at"].get(job_id),
                "status": job["status"],
                "error": job.get("error"),
                "stage": detail.get("stage"),
                "interventions": detail.get("interventions"),
                "promoted": bool(detail.get("promoted")),
                "held_reason": detail.get("held_reason"),
                "candidate": job.get("result_checkpoint_id"),
                "promote_only_if_decisive": (job.get("config") or {}).get(
                    "promote_only_if_decisive"
                ),
            }
            if row["candidate"] is not None:
                gate = c.get(f"/api/checkpoints/{row['candidate']}/gate")
                if gate.status_code == 200:
                    row["gate"] = evidence(gate.json())
            rows.append(row)
    promoted = [r for r in rows if r["promoted"]]
    gaps = [
        {
            "from_job": a["job"],
            "to_job": b["job"],
            "steps": b["trigger_step"] - a["trigger_step"],
            "decisive": b["gate"]["decisive"],
        }
        for a, b in itertools.pairwise(promoted)
    ]
    return {
        "online_jobs": rows,
        "promotions": len(promoted),
        "promoted_checkpoints": [r["candidate"] for r in promoted],
        "every_promotion_not_worse": all(r.get("gate", {}).get("not_worse") for r in promoted),
        "promotion_gaps": gaps,
        "gaps_respected": all(g["steps"] >= flight["promote_every"] or g["decisive"] for g in gaps),
        "jobs_by_outcome": _count(
            "promoted"
            if r["promoted"]
            else r["stage"]
            if r["status"] == "succeeded" and r["stage"] == "held"
            else "gate failed"
            if r.get("gate") and not r["gate"]["passed"]
            else f"{r['status']}"
            for r in rows
        ),
    }


def _count(values: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return dict(sorted(out.items()))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Fly the scenario, print the count and the checks, write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--river", type=int, default=11)
    parser.add_argument("--ic", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--step-hz", type=float, default=10.0)
    parser.add_argument("--settle-s", type=float, default=300.0, help="wait for the last jobs")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    results: dict[str, Any] = {"context": machine_context(), "settings": vars(args) | {}}
    results["settings"]["out"] = str(args.out)
    data_dir = Path(tempfile.mkdtemp(prefix="spar-bench-online-gate-"))
    password = secrets.token_urlsafe(12)
    try:
        with live_server(data_dir, admin_password=password) as server:
            worker = spawn_worker(default_sqlite_url(data_dir), data_dir, "bench-online-gate")
            try:
                t0 = time.monotonic()
                wait_ready(worker, timeout_s=900)
                results["worker_warm_up_s"] = round(time.monotonic() - t0, 1)
                print(f"worker ready after {results['worker_warm_up_s']} s", flush=True)
                token = server.login("admin", password)
                flight = fly(server, token, args)
                results["flight"] = flight
                results |= collect(server, token, flight)
            finally:
                stop_worker(worker)
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    print(
        f"sortie: {results['flight']['steps']} steps, {results['flight']['interventions']}"
        f" interventions, {len(results['online_jobs'])} online jobs {results['jobs_by_outcome']}"
    )
    print(f"promotions: {results['promotions']} {results['promoted_checkpoints']}")
    fast = results["flight"]["fast_updates"]
    print(
        f"fast path: {sum(u['offered'] for u in fast)} candidates swapped into the sortie,"
        f" {sum(not u['passed'] for u in fast)} refused"
    )
    print(
        f"every promotion's paired evidence says not worse: {results['every_promotion_not_worse']}"
    )
    print(f"promotion gaps respected: {results['gaps_respected']} {results['promotion_gaps']}")
    write_results(args.out, results)
    return results


if __name__ == "__main__":
    main()
