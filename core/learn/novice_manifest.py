"""The novice's record: its evaluation table, and the manifest that names how it was made.

``evaluate_novice`` flies the novice beside a random policy and the scripted overseer
(the manifest's table); ``write_novice`` saves the checkpoint and, beside it, a JSON
manifest with the command, seed, versions, git provenance (commit, and whether ``core/``
had uncommitted changes) and the training history, so the shipped file can be checked
against the run that made it (``tests/core/model/test_novice_manifest.py``).
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from core.learn.pretrain import PretrainResult
from core.learn.rollout import (
    EvalResult,
    evaluate_overseer_alone,
    evaluate_policy,
    evaluate_random,
    make_env_factory,
)
from core.learn.seeds import TRAIN_RIVER_SEEDS, EpisodeSpec, novice_eval_specs
from core.model import RiverNet
from core.model.checkpoint import CheckpointMeta, save_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.sim import RiverEnv

METHOD = "pretrain-ppo"
MANIFEST_VERSION = 1
# Manifest metrics key -> controller name in its table.
NOVICE_TABLE_KEYS = {
    "novice_sampled": "novice (sampled)",
    "novice_greedy": "novice (greedy)",
    "random": "random",
    "overseer_alone": "overseer-alone",
    "novice_with_overseer": "novice + overseer",
}


@dataclass(frozen=True)
class NoviceMetrics:
    """The novice beside a random policy and the scripted overseer flying alone, plus the
    novice with the overseer deciding (the HITL data regime of the later experiments)."""

    specs: tuple[EpisodeSpec, ...]
    results: dict[str, EvalResult]  # keyed like NOVICE_TABLE_KEYS, in its order

    def table(self) -> list[dict[str, Any]]:
        """One row per controller: mean episodic reward, coverage, steps, interventions."""
        return [
            {
                "controller": r.name,
                "mean_reward": r.mean_reward,
                "mean_coverage": r.mean_coverage,
                "mean_steps": r.mean_steps,
                "intervention_rate": r.intervention_rate,
            }
            for r in self.results.values()
        ]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record with the per-episode detail."""
        return {
            "preset": "medium",
            "specs": [asdict(s) for s in self.specs],
            "table": self.table(),
            **{key: r.to_dict() for key, r in self.results.items()},
        }


def evaluate_novice(
    net: RiverNet,
    *,
    seed: int = 0,
    specs: Sequence[EpisodeSpec] | None = None,
    env_factory: Callable[[int], RiverEnv] | None = None,
) -> NoviceMetrics:
    """The manifest's evaluation: 20 ICs on evaluation rivers (medium preset).

    Every controller meets the same ICs; episode ``i`` samples with seed ``seed + i``.
    """
    specs = list(specs) if specs is not None else novice_eval_specs()
    factory = env_factory or make_env_factory("medium")
    names = NOVICE_TABLE_KEYS
    results = {
        "novice_sampled": evaluate_policy(
            factory, net, specs, greedy=False, seed=seed, name=names["novice_sampled"]
        ),
        "novice_greedy": evaluate_policy(
            factory, net, specs, greedy=True, seed=seed, name=names["novice_greedy"]
        ),
        "random": evaluate_random(factory, specs, seed=seed),
        "overseer_alone": evaluate_overseer_alone(factory, specs, seed=seed),
        "novice_with_overseer": evaluate_policy(
            factory,
            net,
            specs,
            greedy=False,
            seed=seed,
            overseer=ScriptedOverseer(seed=seed),
            name=names["novice_with_overseer"],
        ),
    }
    return NoviceMetrics(specs=tuple(specs), results=results)


def format_table(metrics: NoviceMetrics) -> str:
    """The metrics table as aligned text."""
    n = len(metrics.specs)
    lines = [
        f"{'controller':<20} {'mean reward':>12} {'mean coverage':>14} {'mean steps':>11}"
        f" {'interventions':>14}   ({n} ICs, medium, evaluation rivers)"
    ]
    for row in metrics.table():
        lines.append(
            f"{row['controller']:<20} {row['mean_reward']:>12.2f} "
            f"{row['mean_coverage']:>14.3f} {row['mean_steps']:>11.1f} "
            f"{row['intervention_rate']:>14.3f}"
        )
    return "\n".join(lines)


def file_sha256(path: Path) -> str:
    """sha256 hex of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _git(repo: Path, *args: str) -> str | None:
    """stdout of ``git -C repo ARGS``, or None when git (or the repository) is not there."""
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout


def git_commit(repo: Path) -> str | None:
    """The repository's HEAD commit, or None when git is not available."""
    out = _git(repo, "rev-parse", "HEAD")
    if out is None:
        return None
    return out.strip() or None


def git_dirty(repo: Path) -> bool | None:
    """Whether ``core/`` has uncommitted changes (None when git is not available): a
    dirty tree means the recorded commit does not fully describe the code that ran."""
    out = _git(repo, "status", "--porcelain", "--", ".")
    return None if out is None else bool(out.strip())


def manifest_path_for(checkpoint: Path) -> Path:
    """The manifest beside a checkpoint: same name, ``.json``."""
    return checkpoint.with_suffix(".json")


def write_novice(
    result: PretrainResult,
    metrics: NoviceMetrics | None,
    out: Path,
    *,
    command: str,
    wall_seconds: float,
) -> Path:
    """Save the checkpoint and its manifest beside it; return the manifest path."""
    cfg = result.config
    hyper = asdict(cfg)
    meta = CheckpointMeta(
        method=METHOD,
        hyperparams=hyper,
        data={
            "preset": cfg.preset,
            "train_river_seeds": cfg.train_river_seeds(),
            "train_river_seed_range": [TRAIN_RIVER_SEEDS.start, TRAIN_RIVER_SEEDS.stop],
            "iterations_run": len(result.history),
            "episodes": len(result.history) * cfg.episodes_per_iteration,
        },
        metrics={} if metrics is None else {"table": metrics.table()},
    )
    digest_payload = save_checkpoint(out, result.net, meta)
    core_dir = Path(__file__).resolve().parents[1]
    manifest = {
        "manifest_version": MANIFEST_VERSION,
        "checkpoint": out.name,
        "sha256": file_sha256(out),
        "payload_sha256": digest_payload,
        "method": METHOD,
        "command": command,
        "seed": cfg.seed,
        "git_commit": git_commit(core_dir),
        "git_core_dirty": git_dirty(core_dir),
        "torch_version": torch.__version__,
        "python_version": platform.python_version(),
        "net_config": result.net.cfg.to_dict(),
        "pretrain_config": hyper,
        "stop_reason": result.stop_reason,
        "iterations_run": len(result.history),
        "train_seconds": result.train_seconds,
        "wall_seconds": wall_seconds,
        "history": [asdict(s) for s in result.history],
        "metrics": None if metrics is None else metrics.to_dict(),
    }
    path = manifest_path_for(out)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)
    return path
