"""What serving the map through the console costs (``server.map.proxy``), both paths
in one run so that the ratio compares like with like on the same loaded machine:

- ``relay_round_trip_ms``: a frame to an echo server and back, directly and through the
  console's relay (``bench.map_relay``), for a small frame (64 B, a camera pose) and a
  large one (64 KiB, an FPV image's size); p50 / p95, the added milliseconds and the
  ratio of the p50s;
- ``relay_throughput_mb_s``: a stream of 64 KiB frames from the map to the viewer, MB/s
  directly and through the relay, and the ratio;
- ``viser_step_to_viewer_ms``: the real thing. A console with its map; one viewer on
  viser's loopback port and one through the console's ``/map`` with a session cookie,
  connected at once; per step (``add_step`` + ``update_drone``) the time until each
  viewer has the first frame sent after it. The added milliseconds are per step,
  proxied minus direct, so viser's own sending windows cancel out; except where the two
  viewers' first frames after a step fall in different windows (one window is about
  16-20 ms): those steps make the p95 of ``added_ms``, the p50 and mean are the relay's.

The viewers offer permessage-deflate, as browsers do, and uvicorn (``spar serve``'s
defaults) accepts it: the console then deflates every frame it sends to the browser,
viser's already zstd-compressed ones included. ``proxied_no_deflate`` shows the relay
without that cost (uvicorn's ``ws_per_message_deflate=False``, a server-wide setting).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
from websockets.sync.client import connect
from websockets.sync.connection import Connection

from bench.map_viewer import MapViewer
from core.sim import RiverConfig, RiverEnv
from core.sim.kinematics import Pose
from server.embedded import free_port, live_server
from server.security import SESSION_COOKIE

ROOT = Path(__file__).resolve().parent.parent
SMALL, LARGE = 64, 64 * 1024
STREAM_FRAMES = 400


def _ms_stats(seconds: list[float]) -> dict[str, float]:
    ms = np.array(seconds) * 1000
    return {
        "p50": round(float(np.percentile(ms, 50)), 4),
        "p95": round(float(np.percentile(ms, 95)), 4),
        "mean": round(float(ms.mean()), 4),
    }


def _round_trips(ws: Connection, size: int, n: int) -> list[float]:
    frame = os.urandom(size)
    for _ in range(20):  # warm-up
        ws.send(frame)
        ws.recv(timeout=10)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        ws.send(frame)
        echoed = ws.recv(timeout=10)
        out.append(time.perf_counter() - t0)
        assert echoed == frame, "the relay altered a frame"
    return out


def _stream(ws: Connection, size: int, n: int) -> float:
    """MB/s of ``n`` frames of ``size`` bytes sent by the map."""
    t0 = time.perf_counter()
    ws.send(f"blast:{n}:{size}".encode())
    got = sum(len(ws.recv(timeout=30)) for _ in range(n))
    return got / (time.perf_counter() - t0) / 1e6


@contextmanager
def _process(*args: str) -> Iterator[None]:
    """``python -m bench.map_relay ARGS`` until the block ends, once its port listens."""
    proc = subprocess.Popen([sys.executable, "-m", "bench.map_relay", *args], cwd=ROOT)
    try:
        deadline = time.monotonic() + 30
        while True:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", int(args[1]))) == 0:
                    break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"bench.map_relay {args[0]} did not start")
            time.sleep(0.05)
        yield
    finally:
        proc.terminate()
        proc.wait(10)


def relay_figures(n_small: int, n_large: int) -> dict[str, Any]:
    """The relay alone against an echo server, each in a process of its own: directly,
    relayed with permessage-deflate (which browsers offer and uvicorn accepts), and
    relayed without it."""
    echo_port, front_port = free_port(), free_port()
    echo_url = f"ws://127.0.0.1:{echo_port}/"
    front_url = f"ws://127.0.0.1:{front_port}/relay"
    paths: dict[str, tuple[str, Literal["deflate"] | None]] = {
        "direct": (echo_url, None),  # viser's server offers no compression
        "proxied": (front_url, "deflate"),
        "proxied_no_deflate": (front_url, None),
    }
    results: dict[str, Any] = {"round_trip_ms": {}, "throughput_mb_s": {}}
    with _process("echo", str(echo_port)), _process("front", str(front_port), echo_url):
        for label, size, n in (("small_64B", SMALL, n_small), ("large_64KiB", LARGE, n_large)):
            figures: dict[str, Any] = {}
            for path, (url, compression) in paths.items():
                with connect(url, max_size=None, open_timeout=10, compression=compression) as ws:
                    figures[path] = _ms_stats(_round_trips(ws, size, n))
            direct = figures["direct"]["p50"]
            for path in ("proxied", "proxied_no_deflate"):
                figures[f"{path}_added_ms_p50"] = round(figures[path]["p50"] - direct, 4)
                figures[f"{path}_ratio_p50"] = round(figures[path]["p50"] / direct, 3)
            results["round_trip_ms"][label] = figures
        rates: dict[str, float] = {}
        for path, (url, compression) in paths.items():
            with connect(url, max_size=None, open_timeout=10, compression=compression) as ws:
                _stream(ws, LARGE, 20)  # warm-up
                rates[path] = round(_stream(ws, LARGE, STREAM_FRAMES), 1)
        for path in ("proxied", "proxied_no_deflate"):
            rates[f"{path}_ratio"] = round(rates[path] / rates["direct"], 3)
        results["throughput_mb_s"] = rates
    return results


class ArrivalViewer(MapViewer):
    """A viewer of the map noting when each frame arrives."""

    def __init__(self, url: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(url, headers)
        self.arrivals: list[float] = []

    def on_message(self, data: str | bytes) -> None:
        self.arrivals.append(time.perf_counter())


def _first_after(arrivals: list[float], t0: float) -> float | None:
    i = int(np.searchsorted(np.array(arrivals), t0))
    return arrivals[i] if i < len(arrivals) else None


def _step_latencies(
    starts: list[float], direct: ArrivalViewer, proxied: ArrivalViewer
) -> dict[str, Any]:
    direct_s, proxied_s, added_s = [], [], []
    for t0 in starts:
        d, p = _first_after(direct.arrivals, t0), _first_after(proxied.arrivals, t0)
        if d is None or p is None:
            continue
        direct_s.append(d - t0)
        proxied_s.append(p - t0)
        added_s.append(p - d)
    if len(added_s) < len(starts) // 2:
        raise RuntimeError(f"only {len(added_s)} of {len(starts)} steps reached both viewers")
    direct_stats, proxied_stats = _ms_stats(direct_s), _ms_stats(proxied_s)
    return {
        "direct": direct_stats,
        "proxied": proxied_stats,
        "added_ms": _ms_stats(added_s),
        "ratio_p50": round(proxied_stats["p50"] / direct_stats["p50"], 3),
        "steps_measured": len(added_s),
    }


def viser_figures(n_steps: int, period_s: float) -> dict[str, Any]:
    """Per step: direct and proxied time to the first frame after it, and the difference;
    pose only, then with a 640x480 FPV frame (shown 160x120 on the frustum)."""
    env = RiverEnv(RiverConfig(preset="medium", river_seed=7))
    env.reset(seed=0)
    river = env.river
    poses = []
    for i in range(n_steps):
        x, y = river.point_at(20.0 + i)
        poses.append(Pose(x, y, 8.0, river.heading_at(20.0 + i)))
    frames = [env.render_rgb((640, 480), pose=pose) for pose in poses[:10]]
    out: dict[str, Any] = {"pace_hz": round(1 / period_s, 1)}
    with (
        tempfile.TemporaryDirectory() as tmp,
        live_server(Path(tmp), map_enabled=True, map_port=free_port()) as live,
    ):
        map_server = live.state.map_server
        assert map_server is not None
        token = live.login("admin", live.admin_password)
        headers = {"Cookie": f"{SESSION_COOKIE}={token}", "Origin": live.url}
        for sortie, (label, fpv) in enumerate((("pose_only", False), ("with_fpv", True)), 1):
            map_server.add_sortie(sortie, river)
            with (
                ArrivalViewer(map_server.url.replace("http://", "ws://")) as direct,
                # permessage-deflate offered, as a browser offers it
                ArrivalViewer(f"{live.ws_url}/map", headers) as proxied,
            ):
                time.sleep(1.0)  # the rivers' replay drains to both
                starts = []
                for i, pose in enumerate(poses):
                    starts.append(time.perf_counter())
                    map_server.add_step(sortie, pose, i % 10 == 0, False)
                    map_server.update_drone(sortie, pose, frames[i % 10] if fpv else None)
                    time.sleep(period_s)
                time.sleep(0.5)
            out[label] = _step_latencies(starts, direct, proxied)
    return out


def proxy_figures(n_small: int = 1000, n_large: int = 300, n_steps: int = 200) -> dict[str, Any]:
    """Every figure of this module, for bench/map.py's results."""
    relay = relay_figures(n_small, n_large)
    return {
        "relay_round_trip_ms": relay["round_trip_ms"],
        "relay_throughput_mb_s": relay["throughput_mb_s"],
        "viser_step_to_viewer_ms": viser_figures(n_steps, period_s=0.05),
    }
