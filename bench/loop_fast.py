"""Online mode's fast path at a 6,000-step cumulative buffer (bench/loop.py's
``step_to_new_weights_s_at_6000``).

A database of its own on the bench's PostgreSQL cluster: seven synthetic sorties of
``bench/retrain.py`` (5,922 steps, seeds 0-6: seeded patch grids, 144 overrides each) are
recorded in the store, and a copy of the novice, registered as trained on them, is promoted
(audited override: it is the parent such a buffer would have). Then one sortie flies river 3
at the console's 10 Hz (sim vehicle, scripted overseer, every step recorded before its
command) with online mode on and the fast path only (``queue_jobs=False``: no worker runs
here, so the full path's jobs do not share the cores with it), so its cumulative buffer
holds 5,922 + t steps at a trigger on step t.

Per admitted update: from the trigger step's end to the first proposal by its weights
(``step_to_new_weights_s_at_6000``: the largest; the median beside it), and where the
seconds went: the dispatch to the fast path's thread, the cache look-up, the buffer
snapshot, the retrain, the fast check (its static checks and the candidate's screen
flights), the file + registry row, the offer, and the wait for the next step boundary.
The retrain's share is reported apart: it is the learner's (``core.learn``), the rest is
the path around it. The loop's own step gaps during the sortie show what the fast path's
thread costs the loop (one process, one GIL).
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.loop_timeline import PacedDecider, Timeline
from bench.retrain import synthetic_buffer
from core.buffer import HitlBuffer
from core.model.checkpoint import checkpoint_bytes, load_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.runner import PolicySlot, ScriptedDecider, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv
from server.online import OnlineRetrainer
from server.online_fast import FastUpdate
from server.sorties.store_sink import StoreSink
from storage.checkpoints import promote, register_candidate
from storage.fleet import get_or_create_sim_scenario, get_or_create_vehicle
from storage.frames import FrameStore
from storage.recorder import SortieRecorder, StepRecord

SYNTHETIC_SEEDS = range(7)  # 7 x 846 = 5,922 steps


class TimedSlot(PolicySlot):
    """A ``PolicySlot`` that notes when each checkpoint was offered (perf_counter)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.offered_at: dict[int | None, float] = {}

    def offer(self, net: Any, checkpoint_id: int | None) -> None:
        """``PolicySlot.offer``, timed."""
        super().offer(net, checkpoint_id)
        self.offered_at.setdefault(checkpoint_id, time.perf_counter())


def record_buffer(recorder: SortieRecorder, vehicle_id: int, buffer: HitlBuffer) -> list[int]:
    """Each episode of ``buffer`` as a closed sortie in the store; their ids."""
    ids = []
    for episode in buffer.episodes:
        sortie_id = recorder.start_sortie(vehicle_id=vehicle_id)
        recorder.record_steps(
            sortie_id,
            [
                StepRecord(
                    t=t,
                    obs=s.obs,
                    agent_action=s.agent_action,
                    executed_action=s.executed_action,
                    intervened=s.intervened,
                    human_action=s.human_action,
                    true_reward=s.true_reward,
                    done=s.done,
                )
                for t, s in enumerate(episode)
            ],
        )
        recorder.end_sortie(sortie_id, end_reason=None)
        ids.append(sortie_id)
    return ids


def seed_store(sessions: Any, engine: Any, data_dir: Path, novice: Path) -> tuple[int, int]:
    """The synthetic sorties and their parent checkpoint, active; (steps, checkpoint id)."""
    buffer = HitlBuffer()
    for seed in SYNTHETIC_SEEDS:
        for episode in synthetic_buffer(seed).episodes:
            buffer.append_episode(episode)
    with sessions() as s:
        vehicle_id = get_or_create_vehicle(s, name="bench-synthetic", kind="sim").id
    ids = record_buffer(SortieRecorder(engine), vehicle_id, buffer)
    net, meta = load_checkpoint(novice)
    data, sha = checkpoint_bytes(net, replace(meta, hyperparams={"bench": "parent of 6,000"}))
    with sessions() as s:
        row = register_candidate(
            s, method="novice", config={}, sha256=sha, data=data, trained_on=ids
        )
        promote(s, row.id, override_reason="bench/loop_fast: the parent of a synthetic buffer")
        return buffer.n_steps, int(row.id)


@dataclass
class _Steps:
    """When each step ended and each proposal was ready (and by which checkpoint)."""

    step_end: dict[int, float]
    proposed: dict[int, tuple[float, int | None]]


def measure_fast_at_6000(
    sessions: Any, engine: Any, data_dir: Path, novice: Path, steps: int, step_hz: float
) -> dict[str, Any]:
    """Seed the store, fly one online sortie with the fast path, time every update."""

    t0 = time.perf_counter()
    base_steps, parent_id = seed_store(sessions, engine, data_dir, novice)
    seeded_s = time.perf_counter() - t0
    frames = FrameStore(data_dir / "frames")
    recorder = SortieRecorder(engine, frames)
    with sessions() as s:
        vehicle_id = get_or_create_vehicle(s, name="bench-fast", kind="sim").id
        scenario_id = get_or_create_sim_scenario(s, preset="medium", river_seed=3).id
    net, _ = load_checkpoint(novice)  # the parent's weights (its meta differs only)
    env = RiverEnv(RiverConfig(preset="medium", river_seed=3))
    sortie_id = recorder.start_sortie(
        vehicle_id=vehicle_id, scenario_id=scenario_id, start_checkpoint_id=parent_id
    )
    slot = TimedSlot(net, parent_id)
    timeline = Timeline()
    media = ThreadPoolExecutor(max_workers=1)
    done: list[tuple[FastUpdate, float]] = []
    online = OnlineRetrainer(
        sessions,
        sortie_id,
        slot=slot,
        data_dir=data_dir,
        queue_jobs=False,
        fast_notice=lambda up: done.append((up, time.perf_counter())),
    )
    sink = StoreSink(recorder, frames, sortie_id, frame_width=160, executor=media)
    decider = PacedDecider(ScriptedDecider(ScriptedOverseer(seed=0), env), step_hz)
    load_before = os.getloadavg()
    try:
        warm_deadline = time.monotonic() + 300
        while not online.fast.warm_up_s.get("total") and time.monotonic() < warm_deadline:  # type: ignore[union-attr]
            time.sleep(0.05)  # the warm-up runs when online mode is switched on
        decider.next_at = time.monotonic()
        episode = fly_episode(
            sim_rig(env, decider, ic_seed=0),
            slot,
            sink=sink,
            observers=[timeline, sink, online],
            seed=0,
            max_steps=steps,
        )
    finally:
        online.close(wait_fast=True)  # nothing left running into the next measurement
        media.shutdown()
    recorder.end_sortie(sortie_id, end_reason=episode.end_reason)
    load_after = os.getloadavg()
    assert online.fast is not None
    return _figures(
        _Steps(timeline.step_end, timeline.proposed),
        slot,
        done,
        online.fast.warm_up_s,
        timeline.gaps_ms()[1],
        {
            "base_steps": base_steps,
            "store_seeding_s": round(seeded_s, 2),
            "sortie_steps": episode.steps,
            "sortie_end": str(episode.end_reason),
            "interventions": episode.interventions,
            "torch_threads_loop": torch.get_num_threads(),
            "torch_threads_fast_path": 1,  # server.online: its thread's initializer
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in load_after],
        },
    )


def _figures(
    steps: _Steps,
    slot: TimedSlot,
    done: list[tuple[FastUpdate, float]],
    warm_up: dict[str, float],
    plain_gaps: list[float],
    context: dict[str, Any],
) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    latencies: list[float] = []
    retrain: list[float] = []
    for up, finished in done:
        row: dict[str, Any] = {
            "t": up.t,
            "buffer_steps": up.steps,
            "labels": up.labels,
            "skipped": up.skipped,
            "passed": up.passed,
            "failures": up.failures,
            "offered": up.offered,
            "stale": up.stale,
            "checkpoint_id": up.checkpoint_id,
            "figures": up.figures,
            "stages_s": dict(up.stages_s),
        }
        trigger = steps.step_end.get(up.t)
        if trigger is not None:
            busy = sum(up.stages_s.values())
            row["stages_s"]["dispatch"] = round(finished - trigger - busy, 4)
        first = [
            at
            for t, (at, ckpt) in sorted(steps.proposed.items())
            if ckpt == up.checkpoint_id and t > up.t
        ]
        if up.offered and first and trigger is not None:
            row["stages_s"]["swap_wait"] = round(first[0] - slot.offered_at[up.checkpoint_id], 4)
            row["step_to_new_weights_s"] = round(first[0] - trigger, 3)
            latencies.append(first[0] - trigger)
            retrain.append(up.stages_s.get("retrain", 0.0))
        rows.append(row)
    stage_names = sorted({k for r in rows if "step_to_new_weights_s" in r for k in r["stages_s"]})
    median_stages = {
        k: round(
            statistics.median(
                r["stages_s"].get(k, 0.0) for r in rows if "step_to_new_weights_s" in r
            ),
            4,
        )
        for k in stage_names
    }
    total = statistics.median(latencies) if latencies else None
    return {
        "step_to_new_weights_s_at_6000": round(max(latencies), 3) if latencies else None,
        "step_to_new_weights_median_s_at_6000": round(total, 3) if total is not None else None,
        "fast_updates": len(done),
        "fast_admitted": len(latencies),
        "fast_refused": sum(1 for up, _ in done if up.skipped is None and not up.passed),
        "fast_stages_median_s": median_stages,
        # The learner's part of the figure, and the path's part without it.
        "fast_retrain_median_s": round(statistics.median(retrain), 3) if retrain else None,
        "fast_without_retrain_median_s": round(
            statistics.median(lat - r for lat, r in zip(latencies, retrain, strict=True)), 3
        )
        if latencies
        else None,
        "fast_warm_up_s": warm_up,
        "fast_loop_step_gap_ms": {
            "median": round(statistics.median(plain_gaps), 3) if plain_gaps else None,
            "p99": round(float(np.percentile(plain_gaps, 99)), 3) if plain_gaps else None,
            "max": round(max(plain_gaps), 3) if plain_gaps else None,
        },
        "fast_context": context,
        "fast_update_rows": rows,
    }
