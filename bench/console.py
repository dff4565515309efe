"""Console latency and capacity: `python bench/console.py [--steps N] [--seconds S]`.

Runs the real console (``server.embedded``: FastAPI + uvicorn on loopback, SQLite with
``synchronous=FULL``) in this process and drives it over HTTP and WebSocket:

- ``proposal_to_client_p95_ms``: proposal ready in the loop (``StepTiming.proposed_at``)
  -> its message received by a WebSocket client on loopback (gate mode; the client
  approves at once). Budget <= 30.
- ``decision_to_command_p95_ms``: decision received by the server (the WebSocket message
  read, before its token is checked) -> vehicle command issued (the step is recorded,
  durably, in between). Budget <= 5. The client decides ``--think-ms`` (150) after each
  proposal arrives, quicker than any person (a simple visual reaction takes about
  200 ms), so the server has done the proposal's own work (its frames' encoding) by
  then, as it has when a person decides.
  ``decision_to_command_instant_p95_ms`` (no budget) is the same with a client that
  answers at once: there the decision also waits for the step's frame PNG, still
  being encoded for the record.
- ``fps_per_viewer_4``: frames per second each of 4 concurrent viewers of one sortie
  receives when its hub is fed 640x480 JPEG frames at 30 fps. Budget >= 29.
- ``sorties_at_10hz``: the most auto-mode sorties (scripted overseer, every step
  recorded with its frames) that each keep >= 9.5 steps/s at a 10 Hz pace with p95 step
  time (proposal -> command) under 100 ms. Budget >= 8.

Prints the figures and writes ``bench/results/console.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from websockets.sync.client import connect

from bench.reporting import machine_context, write_results
from core.runner import Execution, LoopObserver, LoopStep, SimVehicle
from core.sim import RiverEnv
from server.embedded import LiveServer, live_server

RESULTS = Path(__file__).resolve().parent / "results" / "console.json"
BUDGETS = {
    "proposal_to_client_p95_ms": ("<=", 30.0),
    "decision_to_command_p95_ms": ("<=", 5.0),
    "fps_per_viewer_4": (">=", 29.0),
    "sorties_at_10hz": (">=", 8),
}


class Timings(LoopObserver):
    """Per sortie, each step's stage times (``LoopStep.timing``: proposal ready, decision
    received, record durable, command issued)."""

    def __init__(self) -> None:
        self.steps: dict[int, list[LoopStep]] = defaultdict(list)
        self.lock = threading.Lock()

    def for_sortie(self, sortie_id: int, _env: RiverEnv) -> list[LoopObserver]:
        timings = self

        class Watch(LoopObserver):
            def on_step(self, step: LoopStep, execution: Execution) -> None:
                with timings.lock:
                    timings.steps[sortie_id].append(step)

        return [Watch()]


def p95(values: list[float]) -> float:
    return float(np.percentile(values, 95)) if values else float("nan")


def _create(live: LiveServer, token: str, **body: Any) -> int:
    with live.client(token) as c:
        r = c.post("/api/sorties", json={"preset": "medium", "river_seed": 0, **body})
        r.raise_for_status()
        return int(r.json()["id"])


def _post(live: LiveServer, token: str, path: str) -> None:
    with live.client(token) as c:
        c.post(path).raise_for_status()


def _stop(live: LiveServer, token: str, sortie_id: int) -> None:
    """Stop a sortie unless its episode already ended (409)."""
    with live.client(token) as c:
        r = c.post(f"/api/sorties/{sortie_id}/stop")
        if r.status_code != 409:
            r.raise_for_status()


def measure_latency(
    live: LiveServer, token: str, timings: Timings, steps: int, think_s: float
) -> dict[str, Any]:
    """Gate mode, one client approving every proposal ``think_s`` after it arrives; as
    many sorties, one after another, as it takes to collect ``steps`` steps (an episode
    can end sooner)."""
    to_client: list[float] = []
    to_command: list[float] = []
    ic_seed = 3
    while len(to_command) < steps:
        client, command = _latency_sortie(
            live, token, timings, steps - len(to_command), think_s, ic_seed
        )
        if not command:
            raise RuntimeError(f"a gate-mode sortie (IC seed {ic_seed}) recorded no step")
        to_client += client
        to_command += command
        ic_seed += 1
    return {
        "proposal_to_client_p95_ms": p95(to_client),
        "proposal_to_client_p50_ms": float(np.median(to_client)),
        "decision_to_command_p95_ms": p95(to_command),
        "decision_to_command_p50_ms": float(np.median(to_command)),
        "latency_steps": len(to_command),
        "latency_sorties": ic_seed - 3,
    }


def _latency_sortie(
    live: LiveServer, token: str, timings: Timings, steps: int, think_s: float, ic_seed: int
) -> tuple[list[float], list[float]]:
    """One gate-mode sortie of at most ``steps`` steps: its proposal -> client and
    decision -> command latencies (ms)."""
    sid = _create(live, token, mode="gate", ic_seed=ic_seed)
    received: dict[int, float] = {}
    with connect(f"{live.ws_url}/api/sorties/{sid}/ws?token={token}") as ws:
        _post(live, token, f"/api/sorties/{sid}/start")
        while len(received) < steps:
            raw = ws.recv(timeout=30)
            if isinstance(raw, bytes):
                continue
            message = json.loads(raw)
            if message["type"] == "proposal" and message["t"] not in received:
                received[message["t"]] = time.monotonic()
                if think_s > 0:
                    time.sleep(think_s)
                ws.send(json.dumps({"type": "decide", "t": message["t"], "action": None}))
            if message["type"] == "state" and message["state"] == "ended":
                break
    _stop(live, token, sid)
    proposed = {s.t: s.timing.proposed_at for s in timings.steps[sid]}
    to_client = [(at - proposed[t]) * 1e3 for t, at in received.items() if t in proposed]
    to_command = [(s.timing.commanded_at - s.timing.decided_at) * 1e3 for s in timings.steps[sid]]
    return to_client, to_command


def measure_viewers(live: LiveServer, token: str, seconds: float) -> dict[str, Any]:
    """Four viewers of one sortie; its hub is fed 640x480 JPEG frames at 30 fps.

    The frames are the simulator's own, rendered and encoded beforehand, so the figure
    is the fan-out's (hub + WebSocket), not the loop's pace (``sorties_at_10hz`` is).
    """
    from server.sorties.hub import FRAME_RGB_JPEG
    from server.sorties.media import encode_jpeg

    sid = _create(live, token, mode="gate", ic_seed=5)
    run = live.state.manager.get(sid)
    assert run is not None
    vehicle = run.loop.vehicle
    assert isinstance(vehicle, SimVehicle)  # a sim sortie: its frames come from a RiverEnv
    env = vehicle.env
    jpegs = [encode_jpeg(env.render_rgb((640, 480)))] * 2
    counts = [0, 0, 0, 0]
    stop = threading.Event()
    ready = threading.Barrier(5)

    def viewer(i: int) -> None:
        with connect(f"{live.ws_url}/api/sorties/{sid}/ws?token={token}") as ws:
            ready.wait()
            while not stop.is_set():
                try:
                    raw = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(raw, bytes) and raw[0] == FRAME_RGB_JPEG:
                    counts[i] += 1

    threads = [threading.Thread(target=viewer, args=(i,), daemon=True) for i in range(4)]
    for th in threads:
        th.start()
    ready.wait()
    sent = 0
    period = 1 / 30
    started = time.monotonic()
    start_counts: list[int] = []
    while (elapsed := time.monotonic() - started) < seconds + 1.0:
        if not start_counts and elapsed >= 1.0:  # one second of warm-up
            start_counts, window_start, sent_at_start = list(counts), time.monotonic(), sent
        run.hub.publish_frame(FRAME_RGB_JPEG, sent, jpegs[sent % 2])
        sent += 1
        time.sleep(max(0.0, started + sent * period - time.monotonic()))
    window = time.monotonic() - window_start
    end_counts = list(counts)
    stop.set()
    for th in threads:
        th.join(5)
    _stop(live, token, sid)
    per_viewer = [(e - s) / window for s, e in zip(start_counts, end_counts, strict=True)]
    return {
        "fps_per_viewer_4": min(per_viewer),
        "fps_per_viewer_each": per_viewer,
        "source_fps": (sent - sent_at_start) / window,
        "jpeg_bytes": len(jpegs[0]),
    }


def trial(live: LiveServer, token: str, timings: Timings, n: int, seconds: float) -> dict[str, Any]:
    """``n`` auto sorties at 10 Hz; each one's rate and p95 busy time over ``seconds``."""
    ids = [_create(live, token, mode="auto", step_hz=10, ic_seed=10 + i) for i in range(n)]
    for sid in ids:
        _post(live, token, f"/api/sorties/{sid}/start")
    time.sleep(1.0)
    window_start = time.monotonic()
    time.sleep(seconds)
    window_end = time.monotonic()
    for sid in ids:
        _stop(live, token, sid)
    rates: list[float] = []
    busy: list[float] = []
    for sid in ids:
        inside = [
            s for s in timings.steps[sid] if window_start <= s.timing.commanded_at <= window_end
        ]
        rates.append(len(inside) / (window_end - window_start))
        busy.extend((s.timing.commanded_at - s.timing.proposed_at) * 1e3 for s in inside)
    return {"sorties": n, "min_steps_per_s": min(rates), "p95_step_ms": p95(busy)}


def measure_capacity(
    live: LiveServer, token: str, timings: Timings, seconds: float, limit: int
) -> dict[str, Any]:
    """Raise the number of sorties until one of them cannot keep up."""
    trials, best = [], 0
    for n in (1, 2, 4, 6, 8, 10, 12, 14, 16):
        if n > limit:
            break
        result = trial(live, token, timings, n, seconds)
        result["ok"] = result["min_steps_per_s"] >= 9.5 and result["p95_step_ms"] < 100.0
        trials.append(result)
        print(
            f"  {n:>2} sorties: min {result['min_steps_per_s']:.2f} steps/s,"
            f" p95 step {result['p95_step_ms']:.1f} ms",
            flush=True,
        )
        if not result["ok"]:
            break
        best = n
    return {"sorties_at_10hz": best, "capacity_trials": trials}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="gate-mode steps for latencies")
    parser.add_argument(
        "--think-ms", type=float, default=150.0, help="the client's time to decide, per step"
    )
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring window per trial")
    parser.add_argument("--max-sorties", type=int, default=16)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--port", type=int, default=None, help="loopback port (default: free)")
    args = parser.parse_args(argv)
    timings = Timings()
    with (
        tempfile.TemporaryDirectory() as data_dir,
        live_server(
            Path(data_dir),
            observer_factory=timings.for_sortie,
            sqlite_synchronous="FULL",
            max_live_sorties=64,
            port=args.port,
        ) as live,
    ):
        token = live.login("admin", live.admin_password)
        figures: dict[str, Any] = {}
        figures |= measure_latency(live, token, timings, args.steps, args.think_ms / 1e3)
        instant = measure_latency(live, token, timings, args.steps, 0.0)
        figures |= {
            "decision_to_command_instant_p95_ms": instant["decision_to_command_p95_ms"],
            "decision_to_command_instant_p50_ms": instant["decision_to_command_p50_ms"],
            "proposal_to_client_instant_p95_ms": instant["proposal_to_client_p95_ms"],
        }
        print(
            f"proposal -> client p95 {figures['proposal_to_client_p95_ms']:.2f} ms;"
            f" decision -> command p95 {figures['decision_to_command_p95_ms']:.2f} ms"
            f" ({args.think_ms:g} ms to decide),"
            f" {figures['decision_to_command_instant_p95_ms']:.2f} ms (at once)",
            flush=True,
        )
        figures |= measure_viewers(live, token, args.seconds)
        print(
            f"fps per viewer (4 viewers) {figures['fps_per_viewer_4']:.1f}"
            f" (source {figures['source_fps']:.1f} fps)",
            flush=True,
        )
        figures |= measure_capacity(live, token, timings, args.seconds, args.max_sorties)
    verdicts = {
        name: (figures[name] <= bound if op == "<=" else figures[name] >= bound)
        for name, (op, bound) in BUDGETS.items()
    }
    results = {
        "figures": figures,
        "budgets": {k: f"{op} {bound}" for k, (op, bound) in BUDGETS.items()},
        "within_budget": verdicts,
        "settings": {
            "steps": args.steps,
            "think_ms": args.think_ms,
            "seconds": args.seconds,
            "sqlite_synchronous": "FULL",
        },
        "machine": machine_context(),
    }
    write_results(args.out, results)
    for name, ok in verdicts.items():
        print(
            f"{name}: {figures[name]:.2f}"
            f" ({'within' if ok else 'OVER'} budget {BUDGETS[name][0]} {BUDGETS[name][1]})"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
