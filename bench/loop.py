"""The learning loop's timings: `python bench/loop.py` -> bench/results/loop.json.

Everything runs as deployed, on a throwaway PostgreSQL cluster: `spar worker` processes
take the jobs, the sortie flies through the one step loop (sim vehicle, scripted
overseer paced at the console's 10 Hz, every step recorded before its command), online
mode queues a product-default retrain every N = 10 steps with new interventions (the
worker's full gate, auto-promote), and the hot-swap watcher offers each promotion to the
loop. The online worker starts its sorties once it said it is ready (the gate's reference
flights made).

- ``step_to_new_weights_s``: from the N-th step (the trigger) to the first proposal by the
  weights it produced (in that sortie or a later one): queue + claim + dataset + retrain +
  candidate + gate + promote + swap (budget <= 2 s on 2 cores, set when the gate flew two
  episodes; the full gate's paired flights cost more, see ``profile``); median and max over
  the promotions seen. ``trigger_to_verdict_s``: from each trigger to its gate's verdict,
  promoted or not.
- ``step_to_new_weights_s_at_6000``: online mode's fast path (``server.online_fast``) on a
  sortie whose cumulative buffer holds ~6,000 steps (``bench/loop_fast.py``): from the
  trigger to the first proposal by the sortie's own fast-checked candidate (budget <= 2 s),
  with its stages and the retrain's share apart (``fast_*``).
- ``full_path_stages_s``: where the full path's seconds go (median over its promoted
  jobs): queueing, the worker's poll (claim), the buffer rebuilt from the store, the
  retrain, the candidate file + registry, the gate's flights, the report + promotion, the
  watcher's poll + load (promotion -> offer) and the wait for the next step (offer -> first
  proposal).
- ``swap_pause_ms``: the longest extra pause a swap adds between two steps: the time from
  one step's end to the next proposal on swap steps, minus the median on the others
  (budget <= 5 ms; negative when no swap step was slower than a median step). Beside it,
  ``swap_cost_isolated_median_ms``: the same difference in a tight loop, free of the
  sorties' scheduling noise.
- ``jobs_per_min_2_workers``: small jobs (product default, 2 epochs, a 2-episode gate and
  a floor of one intervention: the queue's throughput, not the gate's cost) through two
  worker processes, over the window from the first claim to the last finish.

Beside the figures: ``breakdown_s`` per online job (queue, claim, each stage of the job,
promotion -> first proposal), and ``profile``: the components of the online path run in
this process on one torch thread with the last online job's data (dataset, the product
default's retrain, the full gate with and without the reference's flights cached, load +
swap offer), as wall and CPU seconds (CPU time moves less with other load on the machine)
with the functions that take the most own time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.loop_fast import TimedSlot, measure_fast_at_6000
from bench.loop_profile import isolated_swap_cost, profile_components
from bench.loop_timeline import PacedDecider, Timeline, TriggerTimes
from bench.reporting import machine_context, write_results
from bench.worker_procs import REPO, SMALL_JOB_WORKER, spawn_worker, stop_worker, wait_ready
from core.model.checkpoint import load_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv
from server.checkpoint_files import load_registered
from server.online import OnlineRetrainer
from server.sorties.store_sink import StoreSink
from server.swap import ActiveCheckpointWatcher, CheckpointSwapper
from server.worker.requests import queue_retrain
from storage.checkpoints import active_checkpoint, promote, register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.fleet import get_or_create_sim_scenario, get_or_create_vehicle
from storage.frames import FrameStore
from storage.jobs import get_job
from storage.migrate import upgrade
from storage.recorder import SortieRecorder
from storage.sorties import list_sorties
from storage.testing.pg_cluster import PostgresCluster

RESULTS = REPO / "bench" / "results" / "loop.json"
NOVICE = REPO / "core" / "model" / "novice" / "novice.pt"
STEP_HZ = 10.0  # the console's auto-mode pace
EVERY = 10  # online mode's N
BUDGETS = {
    "step_to_new_weights_s": 2.0,
    "step_to_new_weights_s_at_6000": 2.0,
    "swap_pause_ms": 5.0,
}


def measure_online(
    sessions: Any, engine: Any, data_dir: Path, sorties: int, max_steps: int
) -> dict[str, Any]:
    """Fly online sorties until ``sorties`` have ended; measure triggers and swaps."""
    frames = FrameStore(data_dir / "frames")
    recorder = SortieRecorder(engine, frames)
    with sessions() as s:
        vehicle_id = get_or_create_vehicle(s, name="bench-sim", kind="sim").id
    latencies: list[float] = []
    swap_gaps: list[float] = []
    plain_gaps: list[float] = []
    triggers = 0
    outcomes: list[dict[str, Any]] = []
    # Every trigger (job, when, its sortie's timeline) and every sortie's timeline: a job
    # triggered in one sortie may land in the next (the gate takes longer than a sortie's end).
    triggered: list[tuple[int, float, Timeline]] = []
    timelines: list[Timeline] = []
    slots: list[TimedSlot] = []
    media = ThreadPoolExecutor(max_workers=1)
    for k in range(sorties):
        river_seed, ic_seed = 3 + k, k
        with sessions() as s:
            scenario_id = get_or_create_sim_scenario(s, preset="medium", river_seed=river_seed).id
            active = active_checkpoint(s)
            assert active is not None
            start_id = active.id
            net, _ = load_registered(s, active)  # from the store, sha256-checked
        env = RiverEnv(RiverConfig(preset="medium", river_seed=river_seed))
        sortie_id = recorder.start_sortie(
            vehicle_id=vehicle_id, scenario_id=scenario_id, start_checkpoint_id=start_id
        )
        slot = TimedSlot(net, start_id)
        slots.append(slot)
        # The server's own watcher settings (WATCH_INTERVAL_S), as `spar serve` runs it.
        watcher = ActiveCheckpointWatcher(sessions, CheckpointSwapper([slot].copy))
        timeline = Timeline()
        trigger_at = TriggerTimes(timeline)
        online = OnlineRetrainer(sessions, sortie_id, every=EVERY, notice=trigger_at.note)
        sink = StoreSink(recorder, frames, sortie_id, frame_width=160, executor=media)
        decider = PacedDecider(ScriptedDecider(ScriptedOverseer(seed=k), env), STEP_HZ)
        rig = sim_rig(env, decider, ic_seed=ic_seed)
        watcher.start()
        try:
            episode = fly_episode(
                rig,
                slot,
                sink=sink,
                observers=[timeline, sink, online],
                seed=k,
                max_steps=max_steps,
            )
        finally:
            online.close()
            watcher.stop()
        recorder.end_sortie(sortie_id, end_reason=episode.end_reason)  # None: stopped
        triggers += len(online.jobs)
        triggered += [(job_id, at, timeline) for job_id, at in trigger_at.at.items()]
        timelines.append(timeline)
        swap, plain = timeline.gaps_ms()
        swap_gaps += swap
        plain_gaps += plain
        print(
            f"  sortie {sortie_id}: {episode.steps} steps, {len(online.jobs)} online retrains,"
            f" {len(swap)} swaps",
            flush=True,
        )
    media.shutdown()
    _wait_finished(sessions, [job_id for job_id, _, _ in triggered])
    proposals = sorted(p for tl in timelines for p in tl.proposed.values())
    with sessions() as s:
        for job_id, at, timeline in triggered:
            job = get_job(s, job_id)
            detail = job.detail or {}
            gated = (detail.get("stage_s") or {}).get("gated")
            outcomes.append(
                {
                    "job": job_id,
                    "status": str(job.status),
                    "error": job.error,
                    "gate_passed": detail.get("gate_passed"),
                    "gate_decisive": detail.get("gate_decisive"),
                    "gate_episodes": detail.get("gate_episodes"),
                    "promoted": detail.get("promoted"),
                    "gate_failures": detail.get("gate_failures"),
                    "noop_reason": detail.get("noop_reason"),
                    "stage_s": detail.get("stage_s"),
                    # From the trigger to the gate's verdict, whatever it was.
                    "trigger_to_verdict_s": round(
                        float(job.started_at.timestamp()) + timeline.wall_offset + gated - at, 3
                    )
                    if gated is not None and job.started_at is not None
                    else None,
                }
            )
            result = job.result_checkpoint_id
            first = [when for when, ckpt in proposals if ckpt == result and when > at]
            if result is not None and detail.get("promoted") and first:
                latencies.append(first[0] - at)
                offers = [sl.offered_at[result] for sl in slots if result in sl.offered_at]
                outcomes[-1]["breakdown_s"] = breakdown(
                    job, at, first[0], timeline, min(offers) if offers else None
                )
    plain_median = statistics.median(plain_gaps) if plain_gaps else 0.0
    return {
        "full_path_stages_s": full_path_stages(outcomes),
        "online_triggers": triggers,
        "online_jobs": outcomes,
        "swaps_seen": len(swap_gaps),
        "step_to_new_weights_s": round(max(latencies), 3) if latencies else None,
        "step_to_new_weights_median_s": round(statistics.median(latencies), 3)
        if latencies
        else None,
        "step_to_new_weights_all_s": [round(x, 3) for x in latencies],
        "trigger_to_verdict_s": [o["trigger_to_verdict_s"] for o in outcomes],
        "swap_pause_ms": round(max(swap_gaps) - plain_median, 3) if swap_gaps else None,
        "swap_step_gaps_ms": [round(x, 3) for x in swap_gaps],
        "step_gap_median_ms": round(plain_median, 3),
        "step_gap_max_no_swap_ms": round(max(plain_gaps), 3) if plain_gaps else None,
    }


def _wait_finished(sessions: Any, job_ids: list[int], timeout_s: float = 600) -> None:
    """Until every online job has ended (the last ones may still be gating)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with sessions() as s:
            if all(get_job(s, j).status in ("succeeded", "failed", "cancelled") for j in job_ids):
                return
        time.sleep(0.5)


# The full path's stages by name, from ``breakdown``'s keys.
FULL_PATH_STAGES = {
    "queue": "queue_s",
    "worker_poll_claim": "claim_wait_s",
    "buffer_rebuild_from_store": "job_dataset_s",
    "retrain": "job_retrain_s",
    "candidate_file_and_registry": "job_retrained_s",
    "gate_flights": "job_gate_s",
    "gate_report_and_promotion": "job_gated_s",
    "job_end": "job_promoted_s",
    "watcher_poll_and_load": "promoted_to_offer_s",
    "swap_wait_for_next_step": "offer_to_first_proposal_s",
}


def full_path_stages(outcomes: list[dict[str, Any]]) -> dict[str, Any]:
    """Median seconds of each full-path stage over the promoted jobs (their breakdowns),
    with the total and the gate's share."""
    rows = [o["breakdown_s"] for o in outcomes if "breakdown_s" in o]
    out: dict[str, Any] = {"promoted_jobs": len(rows)}
    for name, key in FULL_PATH_STAGES.items():
        values = [r[key] for r in rows if r.get(key) is not None]
        out[name] = round(statistics.median(values), 3) if values else None
    known = [v for k, v in out.items() if k in FULL_PATH_STAGES and v is not None]
    out["sum"] = round(sum(known), 3) if known else None
    if out.get("gate_flights") is not None and out["sum"]:
        out["gate_share"] = round(out["gate_flights"] / out["sum"], 3)
    return out


def breakdown(
    job: Any,
    trigger: float,
    first_proposal: float,
    timeline: Timeline,
    offered: float | None = None,
) -> dict[str, Any]:
    """Where one trigger's seconds went: queueing (trigger -> job row), waiting for a
    worker's claim, the job's stages (``job_<stage>_s``: from that stage's start to the
    next one's: dataset, retrain, retrained = candidate file + registry, gate, gated =
    report stored + promotion, promoted = the job's own end), and from the promotion's
    commit to the first proposal by its weights (the server's watcher poll, the load, and
    the wait for the next step boundary at 10 Hz), which overlaps the job's end; with
    ``offered`` (when the slot got the weights), that last span split at the offer."""

    def perf(at: Any) -> float:
        return float(at.timestamp()) + timeline.wall_offset

    stages = dict(job.detail.get("stage_s") or {})
    order = ["dataset", "retrain", "retrained", "gate", "gated", "promoted"]
    marks = [(k, float(stages[k])) for k in order if k in stages]
    run = perf(job.finished_at) - perf(job.started_at)
    spans = {
        f"job_{name}_s": round(nxt - at, 3)
        for (name, at), (_, nxt) in zip(marks, [*marks[1:], ("end", run)], strict=True)
    }
    return {
        "queue_s": round(perf(job.created_at) - trigger, 3),
        "claim_wait_s": round(perf(job.started_at) - perf(job.created_at), 3),
        "job_run_s": round(run, 3),
        **spans,
        "promoted_to_first_proposal_s": round(
            first_proposal - perf(job.started_at) - float(stages["promoted"]), 3
        )
        if "promoted" in stages
        else None,
        "promoted_to_offer_s": round(offered - perf(job.started_at) - float(stages["promoted"]), 3)
        if "promoted" in stages and offered is not None
        else None,
        "offer_to_first_proposal_s": round(first_proposal - offered, 3)
        if offered is not None
        else None,
    }


def jobs_through_two_workers(
    url: str, sessions: Any, data_dir: Path, sortie_ids: list[int], n_jobs: int
) -> dict[str, Any]:
    """Queue ``n_jobs`` small jobs, run two `spar worker --once`, time the window."""
    with sessions() as s:
        jobs = [
            queue_retrain(
                s,
                sortie_ids=[sortie_ids[i % len(sortie_ids)]],
                hyperparams={"epochs": 2},
            ).id
            for i in range(n_jobs)
        ]
    t0 = time.perf_counter()
    procs = [
        spawn_worker(url, data_dir, f"bench-{i}", *SMALL_JOB_WORKER, "--once") for i in range(2)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=1800)
        if proc.returncode != 0:
            raise RuntimeError(err.decode()[-2000:])
    wall = time.perf_counter() - t0
    with sessions() as s:
        rows = [get_job(s, j) for j in jobs]
    assert all(r.status == "succeeded" for r in rows), [(r.id, r.status, r.error) for r in rows]
    assert all(r.attempts == 1 for r in rows)
    started = min(r.started_at for r in rows if r.started_at is not None)
    finished = max(r.finished_at for r in rows if r.finished_at is not None)
    window = (finished - started).total_seconds()
    per_worker: dict[str, int] = {}
    for r in rows:
        per_worker[str(r.worker)] = per_worker.get(str(r.worker), 0) + 1
    return {
        "jobs": n_jobs,
        "jobs_per_min_2_workers": round(n_jobs / window * 60, 1),
        "jobs_window_s": round(window, 2),
        "jobs_wall_with_process_start_s": round(wall, 2),
        "jobs_per_worker": per_worker,
    }


def _full(args: argparse.Namespace, cluster: Any, data_dir: Path, results: dict[str, Any]) -> None:
    """The full path (worker, full gate), its profile, the swap cost and the two workers."""
    url = cluster.create_database("bench_loop")
    engine = make_engine(url)
    upgrade(engine)
    sessions = make_sessionmaker(engine)
    (data_dir / "checkpoints").mkdir(parents=True)
    novice_copy = data_dir / "checkpoints" / "novice.pt"
    shutil.copyfile(NOVICE, novice_copy)
    _, meta = load_checkpoint(novice_copy)
    assert meta.sha256 is not None
    with sessions() as s:
        novice = register_candidate(
            s, method="novice", config={}, sha256=meta.sha256, path=str(novice_copy)
        )
        promote(s, novice.id)
    print("online mode: one worker process (full gate), sorties at 10 Hz", flush=True)
    worker = spawn_worker(url, data_dir, "bench-online")
    try:
        wait_ready(worker)
        online = measure_online(sessions, engine, data_dir, args.sorties, args.max_steps)
    finally:
        stop_worker(worker)
    results |= online
    started = [j["job"] for j in online["online_jobs"] if "dataset" in (j["stage_s"] or {})]
    if started:  # the data and parent of the last online job, whether it finished or not
        print("component profile (this process, one torch thread)", flush=True)
        results["profile"] = profile_components(sessions, data_dir, started[-1])
    with sessions() as s:
        flown = [x.id for x in list_sorties(s)]
    results |= isolated_swap_cost()
    print(f"{args.jobs} small jobs through two worker processes", flush=True)
    results |= jobs_through_two_workers(url, sessions, data_dir, flown, args.jobs)
    engine.dispose()


def _is_fast_key(key: str) -> bool:
    """A key the fast-path measurement writes."""
    return key.startswith("fast_") or key.endswith("_at_6000")


def _fast(cluster: Any, data_dir: Path, steps: int) -> dict[str, Any]:
    """The fast path's figures, on a database and a data directory of their own."""
    engine = make_engine(cluster.create_database("bench_fast"))
    upgrade(engine)
    try:
        return measure_fast_at_6000(
            make_sessionmaker(engine), engine, data_dir, NOVICE, steps, STEP_HZ
        )
    finally:
        engine.dispose()


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the three measurements, print them and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sorties", type=int, default=2, help="online sorties to fly")
    parser.add_argument("--max-steps", type=int, default=500, help="steps per online sortie")
    parser.add_argument("--jobs", type=int, default=20, help="small jobs for the 2 workers")
    parser.add_argument(
        "--fast-steps", type=int, default=300, help="steps of the fast path's 6,000 sortie"
    )
    parser.add_argument(
        "--only-fast",
        action="store_true",
        help="only the fast path at 6,000; the other figures of --out are kept as they were",
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    data_dir = Path(tempfile.mkdtemp(prefix="spar-bench-loop-"))
    results: dict[str, Any] = {"context": machine_context(), "settings": vars(args) | {}}
    results["settings"]["out"] = str(args.out)
    results["settings"] |= {"step_hz": STEP_HZ, "every": EVERY, "backend": "postgresql"}
    try:
        with PostgresCluster() as cluster:
            print("online fast path at a 6,000-step buffer, a sortie at 10 Hz", flush=True)
            results |= _fast(cluster, data_dir / "fast", args.fast_steps)
            if not args.only_fast:
                _full(args, cluster, data_dir, results)
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    if args.only_fast and args.out.exists():  # keep the full path's figures as measured
        earlier = json.loads(args.out.read_text())
        kept = {k: v for k, v in earlier.items() if not _is_fast_key(k)}
        kept["full_path_context"] = earlier.get("full_path_context", earlier.get("context"))
        kept["full_path_stages_s"] = full_path_stages(kept.get("online_jobs") or [])
        results = kept | {k: v for k, v in results.items() if _is_fast_key(k)}
        results["context"] = machine_context()
    verdicts = {
        k: (results.get(k) is not None and results[k] <= budget) for k, budget in BUDGETS.items()
    }
    results["within_budget"] = verdicts
    for key in (
        "step_to_new_weights_s",
        "step_to_new_weights_median_s",
        "full_path_stages_s",
        "step_to_new_weights_s_at_6000",
        "step_to_new_weights_median_s_at_6000",
        "fast_stages_median_s",
        "fast_retrain_median_s",
        "fast_without_retrain_median_s",
        "swap_pause_ms",
        "swap_cost_isolated_median_ms",
        "jobs_per_min_2_workers",
    ):
        print(f"{key}: {results.get(key)}")
    for key, ok in verdicts.items():
        print(f"  {key} within budget {BUDGETS[key]}: {ok}")
    write_results(args.out, results)
    return results


if __name__ == "__main__":
    main()
