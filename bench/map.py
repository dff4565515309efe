"""Cost of drawing a sortie on the viser map: `python bench/map.py [--steps N] [--hz F]`.

Measures on the ``medium`` river (seed 7), with one viewer connected over the map's
WebSocket (a raw client that reads everything viser broadcasts, so messages really
get serialised and sent):

- ``step_ms``: one ``add_step`` + ``update_drone`` (pose only), p50 / p95 / mean, wall
  clock; ``step_cpu_ms`` the calling thread's CPU time for it, which a loaded machine
  inflates far less than the wall clock (waits for a core or the GIL are not in it);
- ``step_with_fpv_ms`` / ``step_with_fpv_cpu_ms``: the same with a 640x480 FPV frame
  given to ``update_drone`` (downscaled to 160x120 and JPEG-encoded for the frustum);
- ``fpv_render_ms`` (and ``fpv_render_cpu_ms``): rendering that 640x480 frame in the
  simulator, which the map pays only when nobody else (the console's video stream) has
  rendered it already;
- ``viewer_bytes_per_step``: what the viewer received per step, both ways;
- ``add_sortie_ms``: drawing the river (geometry + meshes), once.
- ``proxy``: what serving the map through the console's origin adds (``bench/map_proxy.py``):
  round trips and throughput of the relay alone, direct and relayed, and per step the
  time until a viewer on viser's port and one through the console's ``/map`` get it,
  with the ratios (proxied / direct).

Calls are paced at ``--hz`` (default 50) to leave viser's sender thread its share of the
interpreter, as in a live sortie. Prints the figures and writes ``bench/results/map.json``.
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


from bench.map_proxy import proxy_figures
from bench.map_viewer import MapViewer
from bench.reporting import machine_context, write_results
from core.sim import RiverConfig, RiverEnv
from core.sim.kinematics import Pose
from server.map import MapServer

RESULTS = Path(__file__).resolve().parent / "results" / "map.json"
PORT = 55438  # inside the map tests' private range (55420-55439)


class ByteCountingViewer(MapViewer):
    """A viewer of the map counting the bytes and messages it receives."""

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.bytes = 0
        self.messages = 0

    def on_message(self, data: str | bytes) -> None:
        self.bytes += len(data)
        self.messages += 1


def flight_poses(env: RiverEnv, n: int) -> list[Pose]:
    """Poses 1 m apart along the centre line at 8 m, nose along the river."""
    river = env.river
    out = []
    for i in range(n):
        s = 20.0 + i * 1.0
        x, y = river.point_at(s)
        out.append(Pose(x, y, 8.0, river.heading_at(s)))
    return out


def time_steps(
    map_server: MapServer,
    sortie: int,
    poses: list[Pose],
    frames: list[np.ndarray] | None,
    period_s: float,
    viewer: ByteCountingViewer,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Wall and CPU milliseconds per add_step + update_drone, viewer bytes per step."""
    times, cpu = [], []
    time.sleep(0.5)  # let the river's messages drain before counting
    start_bytes = viewer.bytes
    next_tick = time.perf_counter()
    for i, pose in enumerate(poses):
        fpv = frames[i % len(frames)] if frames is not None else None
        t0, c0 = time.perf_counter(), time.thread_time()
        map_server.add_step(sortie, pose, i % 10 == 0, i == len(poses) - 1)
        map_server.update_drone(sortie, pose, fpv)
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.thread_time() - c0) * 1000)
        next_tick += period_s
        time.sleep(max(0.0, next_tick - time.perf_counter()))
    time.sleep(0.5)  # viser sends in windows: wait for the last ones
    return np.array(times), np.array(cpu), (viewer.bytes - start_bytes) / len(poses)


def _stats(ms: np.ndarray) -> dict[str, float]:
    return {
        "p50": round(float(np.percentile(ms, 50)), 4),
        "p95": round(float(np.percentile(ms, 95)), 4),
        "mean": round(float(ms.mean()), 4),
        "max": round(float(ms.max()), 4),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print the figures and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="timed steps per variant")
    parser.add_argument("--hz", type=float, default=50.0, help="call pace")
    parser.add_argument("--port", type=int, default=PORT)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--proxy-steps", type=int, default=200, help="steps timed direct vs through /map"
    )
    args = parser.parse_args(argv)
    if args.steps < 20 or not 1.0 <= args.hz <= 1000.0:
        parser.error("--steps must be >= 20 and --hz within 1..1000")

    env = RiverEnv(RiverConfig(preset="medium", river_seed=7))
    poses = flight_poses(env, args.steps)
    env.reset(seed=0)
    render_ms, render_cpu = [], []
    frames = []
    for pose in poses[:30]:
        t0, c0 = time.perf_counter(), time.thread_time()
        frames.append(env.render_rgb((640, 480), pose=pose))
        render_ms.append((time.perf_counter() - t0) * 1000)
        render_cpu.append((time.thread_time() - c0) * 1000)

    with MapServer(port=args.port) as map_server, ByteCountingViewer(map_server.url) as viewer:
        t0 = time.perf_counter()
        map_server.add_sortie(1, env.river)
        add_sortie_ms = (time.perf_counter() - t0) * 1000
        map_server.add_sortie(2, env.river)
        plain, plain_cpu, plain_bytes = time_steps(map_server, 1, poses, None, 1 / args.hz, viewer)
        fpv, fpv_cpu, fpv_bytes = time_steps(map_server, 2, poses, frames, 1 / args.hz, viewer)
        viewer_messages = viewer.messages

    proxy = proxy_figures(n_steps=args.proxy_steps)
    step, step_fpv = _stats(plain), _stats(fpv)
    step_cpu, step_fpv_cpu = _stats(plain_cpu), _stats(fpv_cpu)
    render = _stats(np.array(render_ms[1:]))  # the first frame also built the camera
    results = {
        "step_ms": step,
        "step_cpu_ms": step_cpu,
        "step_with_fpv_ms": step_fpv,
        "step_with_fpv_cpu_ms": step_fpv_cpu,
        "fpv_render_ms": render,
        "fpv_render_cpu_ms": _stats(np.array(render_cpu[1:])),
        "viewer_bytes_per_step": {
            "pose_only": round(plain_bytes),
            "with_fpv": round(fpv_bytes),
        },
        "add_sortie_ms": round(add_sortie_ms, 2),
        "proxy": proxy,
        "context": {
            "preset": "medium",
            "river_seed": 7,
            "n_steps": args.steps,
            "pace_hz": args.hz,
            "fpv_in": [640, 480],
            "fpv_shown": list(map_server.fpv_size),
            "viewer_messages": viewer_messages,
            **machine_context(),
        },
    }
    print(
        f"add_step + update_drone: p50 {step['p50']} ms, p95 {step['p95']} ms; with FPV: "
        f"p50 {step_fpv['p50']} ms, p95 {step_fpv['p95']} ms (+ render {render['p50']} ms "
        f"if not yet rendered); CPU p50 {step_cpu['p50']} / {step_fpv_cpu['p50']} ms; viewer gets "
        f"{plain_bytes:.0f} / {fpv_bytes:.0f} B per step; add_sortie {add_sortie_ms:.1f} ms"
    )
    rtt, rate = proxy["relay_round_trip_ms"], proxy["relay_throughput_mb_s"]
    viser_step = proxy["viser_step_to_viewer_ms"]
    small, large = rtt["small_64B"], rtt["large_64KiB"]
    print(
        f"relay round trip added (p50): 64 B +{small['proxied_added_ms_p50']} ms "
        f"(x{small['proxied_ratio_p50']}); 64 KiB +{large['proxied_added_ms_p50']} ms "
        f"(x{large['proxied_ratio_p50']}) with permessage-deflate, "
        f"+{large['proxied_no_deflate_added_ms_p50']} ms without; throughput "
        f"{rate['direct']} MB/s direct, {rate['proxied']} relayed "
        f"(x{rate['proxied_ratio']}), {rate['proxied_no_deflate']} without deflate"
    )
    for label in ("pose_only", "with_fpv"):
        v = viser_step[label]
        print(
            f"viser step -> viewer ({label}): p50 {v['direct']['p50']} ms direct, "
            f"{v['proxied']['p50']} ms through /map (x{v['ratio_p50']}; added p50 "
            f"{v['added_ms']['p50']} ms, mean {v['added_ms']['mean']} ms)"
        )
    write_results(args.out, results)
    return results


if __name__ == "__main__":
    main()
