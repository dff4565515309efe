"""The drone link and the segmenters: `python bench/link.py [--steps N] [--frames-per-river N]`.

Measures, in one process, over real MAVLink on loopback UDP (MAVSDK 4 against the
MAVLink vehicle simulator, ``open_vehicle("mavlink-sim:PORT")``):

- ``decision_to_setpoint_p95_ms``: a decision returned by the decider -> the new setpoint
  received by the vehicle simulator, through ``StepLoop`` (failsafe guard and corridor
  fence on, an in-memory recorder before the command), p95 over ``--steps`` steps that
  each change the setpoint (yaw and altitude steps, so the flight stays in the corridor);
- ``telemetry_hz``: local-position reports per second received by the vehicle;
- per segmenter (``segmenters``): ``segment_ms_640x480`` (segment + patchify one 640x480
  frame, wall-clock median; p95 beside it, and the thread's CPU time, which leaves out
  the preemption a shared machine adds) and ``iou_vs_truth`` (mean IoU against the simulator's
  truth mask) on the report river seeds; the OpenCV segmenter's parameters were chosen on
  the tuning seeds, whose IoU is listed as well. SAM2 is measured when its package and a
  checkpoint (``--sam2-checkpoint``) are present, else listed as skipped with the reason.

Prints the figures and writes ``bench/results/link.json``.
Budgets: decision_to_setpoint_p95_ms <= 20, telemetry_hz >= 10, OpenCV segment +
patchify <= 1 ms per 640x480 frame, OpenCV IoU >= 0.9.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.reporting import machine_context, write_results
from core.model.novice import load_novice
from core.perception.patchify import patchify_mask
from core.perception.sam2_segmenter import Sam2WaterSegmenter, sam2_unavailable_reason
from core.perception.sim_frames import REPORT_RIVER_SEEDS, TUNING_RIVER_SEEDS, sim_frames
from core.perception.water_segmenter import OpenCvWaterSegmenter, mask_iou
from core.runner import Decision, DecisionOrigin, Frame, GroundTruthSegmenter
from core.runner.rigs import link_rig
from core.vehicle import FailsafeGuard, SimSettings, VehicleConfig, open_vehicle

RESULTS = Path(__file__).resolve().parent / "results" / "link.json"
PORT = 55479  # the top of the drone's reserved range (tests count up from 55440)
SETPOINT_BUDGET_MS = 20.0
TELEMETRY_BUDGET_HZ = 10.0
SEGMENT_BUDGET_MS = 1.0
IOU_BUDGET = 0.9
# Yaw and altitude steps: every step moves the setpoint, none leaves the corridor.
ACTIONS = ((1, 0, 1, 1), (1, 2, 1, 1), (0, 1, 1, 1), (2, 1, 1, 1))


class TimedDecider:
    """Overrides every step with the next of ``ACTIONS``; notes when each decision left."""

    def __init__(self) -> None:
        self.decided_at: list[float] = []

    def decide(self, request: Any) -> Decision:
        action = ACTIONS[request.t % len(ACTIONS)]
        self.decided_at.append(time.monotonic())
        return Decision(origin=DecisionOrigin.HUMAN, human_action=action)


class MemorySink:
    """Keeps the steps in memory (the store's durable write is measured by bench/store.py)."""

    def __init__(self) -> None:
        self.steps: list[Any] = []

    def record(self, step: Any) -> None:
        self.steps.append(step)


def measure_link(steps: int, port: int) -> dict[str, Any]:
    """Fly ``steps`` steps over MAVLink; decision -> setpoint latencies and telemetry rate."""
    settings = SimSettings(
        preset="easy",
        river_seed=4,
        ic_seed=2,
        max_speed_m_s=20.0,
        max_climb_m_s=10.0,
        max_yaw_rate_deg_s=360.0,
    )
    with open_vehicle(f"mavlink-sim:{port}", VehicleConfig(), sim_settings=settings) as link:
        sim, vehicle = link.sim, link.vehicle
        assert sim is not None
        vehicle.arm_and_takeoff(8.0)
        window_s = 3.0
        n0, t0 = vehicle.telemetry.position_updates, time.monotonic()
        time.sleep(window_s)
        telemetry_hz = (vehicle.telemetry.position_updates - n0) / (time.monotonic() - t0)
        decider = TimedDecider()
        guard = FailsafeGuard(decider, vehicle, fence=link.fence)
        rig = link_rig(link, guard, GroundTruthSegmenter())
        loop = rig.loop(load_novice().net, sink=MemorySink())
        loop.start()
        before = len(sim.events("setpoint"))
        held = sum(1 for _ in range(steps) if not hasattr(loop.step(), "execution"))
        seen = sim.events("setpoint")[before:]
        vehicle.land()
        vehicle.wait_landed(20.0)
    if held or len(seen) != len(decider.decided_at):
        raise RuntimeError(
            f"{held} holds, {len(seen)} setpoints for {len(decider.decided_at)} decisions"
        )
    lat = np.array(
        [(s.received_at - d) * 1e3 for s, d in zip(seen, decider.decided_at, strict=True)]
    )
    return {
        "decision_to_setpoint_p95_ms": round(float(np.percentile(lat, 95)), 3),
        "decision_to_setpoint_median_ms": round(float(np.median(lat)), 3),
        "decision_to_setpoint_max_ms": round(float(lat.max()), 3),
        "telemetry_hz": round(telemetry_hz, 1),
        "steps": steps,
    }


def measure_segmenter(segmenter: Any, frames: list[Any], *, rounds: int = 3) -> dict[str, Any]:
    """Median / p95 of segment + patchify per frame, and the mean IoU against truth."""
    times, cpu, ious = [], [], []
    for f in frames[:3]:  # warm-up (allocations, OpenCV's first calls)
        patchify_mask(np.asarray(segmenter.segment(Frame(t=0, rgb=f.rgb, truth_mask=f.truth))))
    for r in range(rounds):
        for f in frames:
            frame = Frame(t=0, rgb=f.rgb, truth_mask=f.truth)
            t0, c0 = time.perf_counter(), time.thread_time()
            mask = segmenter.segment(frame)
            patchify_mask(np.asarray(mask))
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            if r == 0:
                ious.append(mask_iou(np.asarray(mask, dtype=np.float32), f.truth))
    ms, cpu_ms = np.array(times) * 1e3, np.array(cpu) * 1e3
    return {
        "segment_ms_640x480": round(float(np.median(ms)), 4),
        "segment_ms_640x480_p95": round(float(np.percentile(ms, 95)), 4),
        # CPU time of this thread: what the code costs, without the shared machine's
        # preemption that the wall-clock p95 above includes.
        "segment_cpu_ms_640x480": round(float(np.median(cpu_ms)), 4),
        "segment_cpu_ms_640x480_p95": round(float(np.percentile(cpu_ms, 95)), 4),
        "iou_vs_truth": round(float(np.mean(ious)), 4),
        "iou_vs_truth_p10": round(float(np.percentile(ious, 10)), 4),
        "frames": len(frames),
    }


def main() -> None:
    """Run the link and segmenter measurements and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--frames-per-river", type=int, default=8)
    parser.add_argument("--sam2-checkpoint", type=Path, default=None)
    parser.add_argument("--port", type=int, default=PORT)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    link = measure_link(args.steps, args.port)
    print(
        f"decision -> setpoint p95 {link['decision_to_setpoint_p95_ms']} ms "
        f"(median {link['decision_to_setpoint_median_ms']}), telemetry {link['telemetry_hz']} Hz"
    )
    report = list(sim_frames(REPORT_RIVER_SEEDS, per_river=args.frames_per_river, seed=1))
    tuning = list(sim_frames(TUNING_RIVER_SEEDS, per_river=args.frames_per_river, seed=0))
    segmenters: dict[str, Any] = {
        "ground-truth": measure_segmenter(GroundTruthSegmenter(), report),
        "opencv-water": measure_segmenter(OpenCvWaterSegmenter(), report),
    }
    segmenters["opencv-water"]["iou_vs_truth_tuning_seeds"] = measure_segmenter(
        OpenCvWaterSegmenter(), tuning, rounds=1
    )["iou_vs_truth"]
    segmenters["opencv-water"]["params"] = OpenCvWaterSegmenter().params.as_dict()
    reason = sam2_unavailable_reason(args.sam2_checkpoint)
    if reason is None:
        segmenters["sam2"] = measure_segmenter(
            Sam2WaterSegmenter(args.sam2_checkpoint), report, rounds=1
        )
    else:
        segmenters["sam2"] = {"skipped": reason}
        print(f"sam2 skipped: {reason}")
    for name, figures in segmenters.items():
        if "skipped" not in figures:
            print(
                f"{name}: {figures['segment_ms_640x480']} ms/frame, IoU {figures['iou_vs_truth']}"
            )
    opencv = segmenters["opencv-water"]
    results = {
        **link,
        "segmenters": segmenters,
        "budgets": {
            "decision_to_setpoint_p95_ms": SETPOINT_BUDGET_MS,
            "telemetry_hz": TELEMETRY_BUDGET_HZ,
            "opencv_segment_ms_640x480": SEGMENT_BUDGET_MS,
            "opencv_iou_vs_truth": IOU_BUDGET,
        },
        "within_budget": {
            "decision_to_setpoint_p95_ms": link["decision_to_setpoint_p95_ms"]
            <= SETPOINT_BUDGET_MS,
            "telemetry_hz": link["telemetry_hz"] >= TELEMETRY_BUDGET_HZ,
            "opencv_segment_ms_640x480": opencv["segment_ms_640x480"] <= SEGMENT_BUDGET_MS,
            "opencv_iou_vs_truth": opencv["iou_vs_truth"] >= IOU_BUDGET,
        },
        "settings": {
            "report_river_seeds": list(REPORT_RIVER_SEEDS),
            "tuning_river_seeds": list(TUNING_RIVER_SEEDS),
            "presets": ["easy", "medium", "hard"],
            "frames_per_river": args.frames_per_river,
            "link": "MAVSDK 4 udpin <- pymavlink udpout, loopback, in one process",
        },
        "context": machine_context(),
    }
    write_results(args.out, results)


if __name__ == "__main__":
    main()
