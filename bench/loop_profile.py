"""The learning loop benchmark's profile (``bench/loop.py``'s ``profile`` and
``swap_cost_isolated_*``): the online path's components run in this process on one torch
thread, as wall and CPU seconds with the functions that take the most own time, and a
swap's own cost between two steps in a tight loop."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from core.model.checkpoint import load_checkpoint
from core.model.novice import novice_path
from core.runner import PolicySlot
from server.checkpoint_files import load_registered
from server.swap import CheckpointSwapper
from storage.jobs import get_job


def _timed(fn: Any, repeats: int) -> tuple[dict[str, float], Any]:
    """Median wall and CPU seconds of ``fn()`` over ``repeats`` calls, and its last value.
    CPU time is what this process itself spent: less moved by other load than wall time."""
    walls: list[float] = []
    cpus: list[float] = []
    value = None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        value = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return {
        "wall_median_s": round(statistics.median(walls), 4),
        "cpu_median_s": round(statistics.median(cpus), 4),
        "wall_min_s": round(min(walls), 4),
    }, value


def _top(fn: Any, n: int = 8) -> list[str]:
    """The ``n`` functions with the most own time in one profiled call of ``fn``."""
    import cProfile
    import pstats

    profiler = cProfile.Profile()
    profiler.runcall(fn)
    stats = pstats.Stats(profiler)
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:n]  # type: ignore[attr-defined]
    return [
        f"{tt * 1e3:.1f} ms own, {calls} calls: {Path(file).name}:{line}({name})"
        for (file, line, name), (_, calls, tt, _, _) in rows
    ]


def profile_components(
    sessions: Any, data_dir: Path, job_id: int, repeats: int = 5, gate_repeats: int = 1
) -> dict[str, Any]:
    """The online path's components in this process, on one torch thread, on the data of
    online job ``job_id``: the product-default retrain, the full gate (reference flown too;
    and with the reference's flights cached, as a worker's jobs after its warm-up), load +
    swap."""
    import torch

    from core.learn.gate_settings import FULL_GATE, gate_specs
    from core.learn.product_default import product_default
    from core.learn.retrain import retrain
    from core.learn.rollout import make_env_factory
    from core.learn.validation_gate import run_gate
    from core.model.checkpoint import save_checkpoint
    from storage.checkpoints import get_checkpoint
    from storage.dataset import build_buffer, build_shadow_episodes, recent_sorties

    torch.set_num_threads(1)
    with sessions() as s:
        job = get_job(s, job_id)
        buffer = build_buffer(s, job.sortie_ids)
        detail = job.detail or {}
        parent_row = get_checkpoint(s, job.base_checkpoint_id or detail["parent_id"])
        parent = load_registered(s, parent_row)
    method, config = product_default()
    dataset_t, _ = _timed(lambda: _build(sessions, job.sortie_ids), repeats)
    retrain_t, (candidate, stats) = _timed(lambda: retrain(parent, buffer, method, config), repeats)
    path = data_dir / "checkpoints" / "profile-candidate.pt"
    sha = save_checkpoint(path, candidate.net, candidate.meta)
    factory = make_env_factory(FULL_GATE.preset)

    def shadow_set() -> Any:
        with sessions() as s:
            ids = recent_sorties(s, exclude=job.sortie_ids, limit=FULL_GATE.shadow_sorties)
            return build_shadow_episodes(s, ids) if ids else None

    shadow_t, shadow = _timed(shadow_set, repeats)

    def gate(cache: dict[Any, Any] | None) -> Any:
        return run_gate(
            candidate_path=path,
            candidate_sha256=sha,
            loss_per_epoch=stats.loss_per_epoch,
            active=parent.net,
            active_sha256=str(parent.meta.sha256),
            env_factory=factory,
            settings=FULL_GATE,
            shadow=shadow,
            cache=cache,
        )

    for river in {spec.river_seed for spec in gate_specs(FULL_GATE)}:
        factory(river)  # the rivers are built once per worker (JobRunner.prepare)
    warm: dict[Any, Any] = {}
    # One cold run (the reference flown too): it fills ``warm`` with the reference's flights.
    gate_cold_t, report = _timed(lambda: gate(warm), 1)
    key = next(k for k in warm if k[0] == parent.meta.sha256)
    only_active = {key: warm[key]}
    gate_warm_t, warm_report = _timed(lambda: gate(dict(only_active)), gate_repeats)
    slot = PolicySlot(parent.net, 1)
    swapper = CheckpointSwapper(lambda: [slot])
    swap_t, _ = _timed(lambda: swapper.deliver(checkpoint_id=2, path=path, sha256=sha), repeats)
    return {
        "buffer_steps": buffer.n_steps,
        "buffer_interventions": buffer.n_interventions,
        "gradient_steps": config.epochs * config.steps_per_epoch,
        "epochs_run": len(stats.loss_per_epoch),
        "dataset_build": dataset_t,
        "retrain_product_default": retrain_t,
        "retrain_top": _top(lambda: retrain(parent, buffer, method, config)),
        "gate_shadow_set_build": shadow_t,
        "gate_full_reference_and_candidate_flown": gate_cold_t,
        "gate_full_reference_cached": gate_warm_t,
        "gate_candidate_episodes": warm_report.simulated["episodes"],
        "gate_candidate_mean_steps": warm_report.simulated["candidate"]["mean_steps"],
        "gate_reference_mean_steps": report.simulated["reference_all"]["mean_steps"],
        "gate_decision": warm_report.simulated["decision"],
        "gate_top": _top(lambda: gate(dict(only_active))),
        "load_and_offer_swap": swap_t,
    }


def _build(sessions: Any, sortie_ids: list[int]) -> Any:
    from storage.dataset import build_buffer

    with sessions() as s:
        return build_buffer(s, sortie_ids)


def isolated_swap_cost(repeats: int = 2_000) -> dict[str, Any]:
    """The swap's own cost between two steps, away from the sorties' scheduling noise:
    swap_pending + the first proposal of the new net, minus a proposal without a swap."""
    import copy

    import numpy as np
    import torch

    from core.actions import NOOP

    net, _ = load_checkpoint(novice_path())
    slot = PolicySlot(net, 1)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 2, (64, 256)).astype(np.uint8)
    gen = torch.Generator().manual_seed(0)
    warm = [copy.deepcopy(net) for _ in range(8)]
    for w in warm:  # as CheckpointSwapper does before offering
        w.act(np.zeros(256, dtype=np.float32), NOOP, greedy=True)
    plain: list[float] = []
    swapped: list[float] = []
    h = None
    for i in range(repeats):
        if i % 2:
            slot.offer(warm[i % len(warm)], 2 + i % len(warm))
        t0 = time.perf_counter()
        did = slot.swap_pending()
        _, h = slot.propose(obs[i % 64], NOOP, h, greedy=False, generator=gen)
        (swapped if did else plain).append((time.perf_counter() - t0) * 1e3)
    return {
        "swap_cost_isolated_median_ms": round(
            statistics.median(swapped) - statistics.median(plain), 4
        ),
        "swap_step_isolated_p99_ms": round(float(np.percentile(swapped, 99)), 4),
        "plain_step_isolated_p99_ms": round(float(np.percentile(plain, 99)), 4),
    }
