"""Retrain and policy-forward timings: `python bench/retrain.py`.

Builds a synthetic cumulative buffer of the paper's size (846 steps over 5 episodes,
144 interventions; seeded random patch grids, no simulator needed), times one retrain
per method at E = 10 (median of several runs after a warm-up) and the batch-1 policy
forward used by runners (``RiverNet.act``: GRU step + policy head + R_phi estimate),
then prints the figures and writes ``bench/results/retrain.json``.
The product default (``core.learn.product_default``: SPAR-Q with its own update budget)
is timed the same way on the same buffer as ``default_retrain_s``, with its CPU seconds
beside the wall time (on shared cores the wall time includes waiting for a core), and
again on 4x and 8x the buffer (``default_retrain_s_at_3384``, ``..._at_6768``): its
bounded cost keeps those flat.
Budgets (ARCHITECTURE.md, issue 9): spar_h_retrain_s <= 1.0 on 2 cores,
default_retrain_s <= 1.0 on one thread, policy_forward_ms <= 0.1.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.reporting import machine_context, write_results
from core.actions import Action
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, build_batch, product_default, retrain
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import CheckpointMeta

N_STEPS, N_EPISODES, N_INTERVENTIONS = 846, 5, 144
RESULTS = Path(__file__).resolve().parent / "results" / "retrain.json"


def _action(rng: np.random.Generator) -> Action:
    a = [int(x) for x in rng.integers(0, 3, 4)]
    a[2] = min(a[2], 1)  # the default switches block 'back'; the policy never proposes it
    return (a[0], a[1], a[2], a[3])


def synthetic_buffer(seed: int = 0) -> HitlBuffer:
    """846 steps in 5 episodes, 144 of them overrides with an action != the agent's."""
    rng = np.random.default_rng(seed)
    lengths = [N_STEPS // N_EPISODES + (i < N_STEPS % N_EPISODES) for i in range(N_EPISODES)]
    overridden = set(rng.choice(N_STEPS, N_INTERVENTIONS, replace=False).tolist())
    buf, k = HitlBuffer(), 0
    for n in lengths:
        steps = []
        for t in range(n):
            a, h = _action(rng), None
            if k in overridden:
                h = _action(rng)
                while h == a:
                    h = _action(rng)
            steps.append(
                HitlStep(
                    obs=rng.integers(0, 2, 256).astype(np.uint8),
                    agent_action=a,
                    human_action=h,
                    executed_action=h or a,
                    intervened=h is not None,
                    true_reward=float(rng.random() < 0.3),
                    done=t == n - 1,
                )
            )
            k += 1
        buf.append_episode(steps)
    return buf


def scaled_buffer(scale: int) -> HitlBuffer:
    """``scale`` synthetic buffers of other seeds end to end (scale x 846 steps)."""
    out = HitlBuffer()
    for seed in range(scale):
        for episode in synthetic_buffer(seed).episodes:
            out.append_episode(episode)
    return out


def time_retrain(
    net: RiverNet,
    buf: HitlBuffer,
    method: Method,
    repeats: int,
    cfg: RetrainConfig | None = None,
) -> float:
    """Median wall time of ``retrain`` (buffer -> checkpoint, batch building included)."""
    return time_retrain_wall_and_cpu(net, buf, method, repeats, cfg)[0]


def time_retrain_wall_and_cpu(
    net: RiverNet,
    buf: HitlBuffer,
    method: Method,
    repeats: int,
    cfg: RetrainConfig | None = None,
) -> tuple[float, float]:
    """Median wall and median CPU seconds of ``retrain`` (default config: E = 10)."""
    cfg = cfg or RetrainConfig(epochs=10)
    retrain((net, CheckpointMeta()), buf, method, cfg)  # warm-up
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        retrain((net, CheckpointMeta()), buf, method, cfg)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def time_policy_forward(net: RiverNet, n: int = 20_000) -> tuple[float, float, float, float]:
    """ms of ``net.act`` (sampled): median, p99, min; median of the pure-torch GRU + head."""
    rng = np.random.default_rng(1)
    obs = rng.integers(0, 2, (64, 256)).astype(np.int8)  # int8, as the simulator emits
    gen = torch.Generator().manual_seed(0)
    h, prev = None, (1, 1, 1, 1)
    for i in range(500):  # warm-up
        step = net.act(obs[i % 64], prev, h, generator=gen)
        h, prev = step.h, step.action
    act_times = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        step = net.act(obs[i % 64], prev, h, generator=gen)
        act_times[i] = time.perf_counter() - t0
        h, prev = step.h, step.action
    torch_times = np.empty(n // 4)
    o = torch.from_numpy(obs[:1].astype(np.float32)).view(1, 1, 256)
    p = torch.ones(1, 1, 4, dtype=torch.long)
    with torch.inference_mode():
        hh = None
        for i in range(len(torch_times) + 200):
            t0 = time.perf_counter()
            z, hh = net.encode(o, p, hh)
            net.policy_logits(z)
            if i >= 200:
                torch_times[i - 200] = time.perf_counter() - t0
    return (
        float(np.median(act_times) * 1e3),
        float(np.percentile(act_times, 99) * 1e3),
        float(act_times.min() * 1e3),
        float(np.median(torch_times) * 1e3),
    )


def main() -> dict[str, Any]:
    """Run the benchmark, print it and write ``bench/results/retrain.json``.

    Retrains are timed with one torch thread: the tensors are tiny (846 x 64), so a
    second intra-op thread buys nothing when the machine is idle and, when the 2 cores
    are shared, makes torch's spinning thread pool 5-10x slower. The worker should do
    the same (``torch.set_num_threads(1)``), which leaves the other core to the runner.
    A 2-thread SPAR-H figure is recorded for comparison.
    """
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = RiverNet(RiverNetConfig())
    buf = synthetic_buffer()
    batch = build_batch(buf, net.cfg)
    assert (buf.n_steps, batch.n_interventions) == (N_STEPS, N_INTERVENTIONS)
    results: dict[str, Any] = {}
    for method in Method:
        key = f"{method.name.lower()}_retrain_s"
        results[key] = round(time_retrain(net, buf, method, repeats=5), 4)
        print(f"{method.value:>10} retrain (E=10, {N_STEPS} steps): {results[key]:.3f} s")
    method, config = product_default()
    wall, cpu = time_retrain_wall_and_cpu(net, buf, method, 5, config)
    results["default_retrain_s"] = round(wall, 4)
    results["default_retrain_cpu_s"] = round(cpu, 4)
    print(
        f"product default {method.value} retrain ({config.epochs} x {config.steps_per_epoch} "
        f"steps, {N_STEPS} steps): {wall:.3f} s wall, {cpu:.3f} s CPU"
    )
    # The cost bound: the same retrain on 4x and 8x the buffer (3,384 and 6,768 steps,
    # the paper's synthetic buffer repeated with other seeds) stays flat, because SPAR-Q
    # takes a fixed number of gradient steps over a capped minibatch.
    for scale in (4, 8):
        big = scaled_buffer(scale)
        wall_k, cpu_k = time_retrain_wall_and_cpu(net, big, method, 3, config)
        key = f"default_retrain_s_at_{big.n_steps}"
        results[key] = round(wall_k, 4)
        results[f"default_retrain_cpu_s_at_{big.n_steps}"] = round(cpu_k, 4)
        print(
            f"product default retrain on {big.n_steps} steps: {wall_k:.3f} s wall, "
            f"{cpu_k:.3f} s CPU"
        )
    torch.set_num_threads(min(2, os.cpu_count() or 1))
    results["spar_h_retrain_s_2_threads"] = round(
        time_retrain(net, buf, Method.SPAR_H, repeats=5), 4
    )
    print(f"    SPAR-H retrain with 2 torch threads: {results['spar_h_retrain_s_2_threads']:.3f} s")
    torch.set_num_threads(1)
    fwd, fwd_p99, fwd_min, fwd_torch = time_policy_forward(net)
    results["policy_forward_ms"] = round(fwd, 4)
    results["policy_forward_p99_ms"] = round(fwd_p99, 4)
    results["policy_forward_min_ms"] = round(fwd_min, 4)
    results["policy_forward_torch_ms"] = round(fwd_torch, 4)
    print(
        f"policy forward (net.act, batch 1): {fwd:.4f} ms median, {fwd_p99:.4f} ms p99,"
        f" {fwd_min:.4f} ms min"
    )
    print(f"policy forward (torch GRU + head, inference_mode): {fwd_torch:.4f} ms")
    results["budgets"] = {
        "spar_h_retrain_s": 1.0,
        "default_retrain_s": 1.0,
        "policy_forward_ms": 0.1,
    }
    results["within_budget"] = {
        "spar_h_retrain_s": results["spar_h_retrain_s"] <= 1.0,
        "default_retrain_s": results["default_retrain_s"] <= 1.0,
        "default_retrain_s_at_6768": results["default_retrain_s_at_6768"] <= 1.0,
        "policy_forward_ms": results["policy_forward_ms"] <= 0.1,
    }
    results["context"] = {
        "torch_threads": 1,
        "torch_threads_note": "retrains and forward timed with 1 torch thread on 2 shared cores",
        "torch": torch.__version__,
        "numpy": np.__version__,
        **machine_context(),
        "buffer": {
            "steps": N_STEPS,
            "episodes": N_EPISODES,
            "interventions": N_INTERVENTIONS,
            "preferences": batch.n_preferences,
        },
        "epochs": 10,
        "retrain_repeats": 5,
        "product_default": {"method": method.value, "retrain": config.to_dict()},
        "timed": "retrain() from a HitlBuffer: batch building, frozen-GRU encoding, E epochs",
        "policy_forward": "RiverNet.act: numpy GRU step + policy head + sampling + R_phi",
    }
    write_results(RESULTS, results)
    return results


if __name__ == "__main__":
    main()
