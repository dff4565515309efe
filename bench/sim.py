"""River simulator speed: `python bench/sim.py [--steps N] [--frames N]`.

Measures, in one process on the ``medium`` river (seed 0):

- ``steps_per_s``: ``RiverEnv.step`` throughput with the 16x16 patch observation (the
  128x128 mask rendered, bridges included, patchified) under a novice-like policy
  (60 % forward, otherwise a uniformly random action); resets are not timed; the median
  of 5 rounds (the machine is shared), the rounds listed beside it;
- ``display_frame_ms``: mean time of one 640x480 RGB display frame along the same flights;
- context: per-preset step rates, p95 frame time, mask-only render time, snapshot +
  restore time (what a lookahead planner pays per probe), river generation time.

Prints the figures and writes ``bench/results/sim.json``.
Budgets (ARCHITECTURE.md): steps_per_s >= 2000, display_frame_ms <= 5.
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
from core.sim import RiverConfig, RiverEnv, make_river
from core.sim.renderer import render_water_mask

RESULTS = Path(__file__).resolve().parent / "results" / "sim.json"
STEPS_BUDGET = 2000.0
FRAME_BUDGET_MS = 5.0
ROUNDS = 5


def _novice_actions(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, size=(n, 4))
    forward = rng.random(n) < 0.6
    actions[forward] = (1, 1, 0, 1)
    return actions


def time_steps(env: RiverEnv, n: int, seed: int = 0) -> tuple[float, int]:
    """Steps per second over ``n`` timed steps, and how many episodes that took."""
    actions = [tuple(int(v) for v in a) for a in _novice_actions(n, seed)]
    episodes = 1
    env.reset(seed=seed)
    elapsed = 0.0
    for i, a in enumerate(actions):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        elapsed += time.perf_counter() - t0
        if terminated or truncated:
            env.reset(seed=seed * 100_000 + i)
            episodes += 1
    return n / elapsed, episodes


def time_frames(env: RiverEnv, n: int, seed: int = 1) -> np.ndarray:
    """Milliseconds of ``n`` display frames taken along a novice flight."""
    env.reset(seed=seed)
    env.render_rgb()  # builds the display camera once; not part of a frame's cost
    times = []
    actions = [tuple(int(v) for v in a) for a in _novice_actions(n, seed)]
    for i, a in enumerate(actions):
        t0 = time.perf_counter()
        env.render_rgb()
        times.append((time.perf_counter() - t0) * 1000)
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset(seed=seed * 100_000 + i)
    return np.array(times)


def time_mask_only(env: RiverEnv, n: int) -> float:
    """Microseconds of rendering the 128x128 mask alone at the current pose."""
    cam = env._mask_camera  # the env's own camera: the same work a step does
    t0 = time.perf_counter()
    for _ in range(n):
        render_water_mask(cam, env.river, env.pose)
    return (time.perf_counter() - t0) / n * 1e6


def time_snapshot_restore(env: RiverEnv, n: int) -> float:
    """Microseconds of one snapshot() + restore() pair."""
    env.reset(seed=3)
    t0 = time.perf_counter()
    for _ in range(n):
        env.restore(env.snapshot())
    return (time.perf_counter() - t0) / n * 1e6


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print the figures and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="timed steps (medium)")
    parser.add_argument("--frames", type=int, default=300, help="timed 640x480 frames")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.steps < 100 * ROUNDS or args.frames < 10:
        parser.error(f"--steps must be >= {100 * ROUNDS} and --frames >= 10")

    t0 = time.perf_counter()
    river = make_river("medium", 0)
    river_ms = (time.perf_counter() - t0) * 1000
    env = RiverEnv(RiverConfig(preset="medium", river_seed=0), river=river)

    # Other processes share the machine: time several rounds and report the median.
    rounds = [time_steps(env, args.steps // ROUNDS, seed=r) for r in range(ROUNDS)]
    rates = sorted(rate for rate, _ in rounds)
    steps_per_s = float(np.median(rates))
    episodes = sum(n for _, n in rounds)
    per_preset = {"medium": round(steps_per_s, 1)}
    for preset in ("easy", "hard"):
        other = RiverEnv(RiverConfig(preset=preset, river_seed=0))
        per_preset[preset] = round(time_steps(other, max(100, args.steps // 4))[0], 1)
    frames = time_frames(env, args.frames)
    noisy = RiverEnv(RiverConfig(preset="medium", river_seed=0, perception_noise=0.5), river=river)
    noisy_steps_per_s, _ = time_steps(noisy, max(100, args.steps // 4))

    results: dict[str, Any] = {
        "steps_per_s": round(steps_per_s, 1),
        "display_frame_ms": round(float(frames.mean()), 3),
        "display_frame_p95_ms": round(float(np.percentile(frames, 95)), 3),
        "steps_per_s_rounds": [round(r, 1) for r in rates],
        "steps_per_s_by_preset": per_preset,
        "steps_per_s_with_noise_0.5": round(noisy_steps_per_s, 1),
        "mask_render_us": round(time_mask_only(env, 2000), 1),
        "snapshot_restore_us": round(time_snapshot_restore(env, 5000), 2),
        "river_generation_ms": round(river_ms, 1),
        "budgets": {"steps_per_s_min": STEPS_BUDGET, "display_frame_ms_max": FRAME_BUDGET_MS},
        "within_budget": bool(steps_per_s >= STEPS_BUDGET and frames.mean() <= FRAME_BUDGET_MS),
        "context": {
            "preset": "medium",
            "river_seed": 0,
            "n_steps": args.steps,
            "n_episodes": episodes,
            "n_frames": args.frames,
            "display_size": [640, 480],
            "policy": "novice: 60% forward, else uniform random",
            "numpy": np.__version__,
            "opencv": __import__("cv2").__version__,
            **machine_context(),
        },
    }
    print(f"steps_per_s         {results['steps_per_s']:>10.1f}  (budget >= {STEPS_BUDGET:.0f})")
    print(
        f"display_frame_ms    {results['display_frame_ms']:>10.3f}  (budget <= {FRAME_BUDGET_MS})"
    )
    print(f"display_frame_p95   {results['display_frame_p95_ms']:>10.3f} ms")
    print(f"by preset           {per_preset}")
    print(f"with noise 0.5      {results['steps_per_s_with_noise_0.5']:>10.1f} steps/s")
    print(f"mask render         {results['mask_render_us']:>10.1f} us")
    print(f"snapshot+restore    {results['snapshot_restore_us']:>10.2f} us")
    print(f"river generation    {results['river_generation_ms']:>10.1f} ms")
    write_results(args.out, results)
    return results


if __name__ == "__main__":
    main()
