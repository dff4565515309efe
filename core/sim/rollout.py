"""Run one simulated episode with a simple policy and keep what is needed to show it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from core.actions import Action, describe_action, validate_action
from core.end_reasons import EndReason
from core.sim.env import RiverEnv
from core.sim.episode_media import fpv_overlay
from core.sim.scripted_pilot import ScriptedPilot

POLICIES = ("random", "scripted")
Policy = Callable[[np.ndarray], Action]


def make_policy(name: str, env: RiverEnv, seed: int) -> Policy:
    """``random`` (uniform over the 81 actions, seeded) or ``scripted`` (river centring)."""
    if name == "random":
        rng = np.random.default_rng(seed)
        return lambda _obs: validate_action(rng.integers(0, 3, size=4))
    if name == "scripted":
        return ScriptedPilot().act
    raise ValueError(f"unknown policy {name!r}; choose one of: {', '.join(POLICIES)}")


@dataclass
class EpisodeRecord:
    """Outcome and trace of one episode."""

    steps: int = 0
    total_reward: float = 0.0
    end_reason: EndReason | None = None
    coverage: float = 0.0
    segments_covered: int = 0
    n_segments: int = 0
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)


def run_episode(
    env: RiverEnv, policy: Policy, *, ic_seed: int, record_frames: bool = True
) -> EpisodeRecord:
    """Fly ``policy`` from the IC of ``ic_seed`` until the episode ends."""
    obs, info = env.reset(seed=ic_seed)
    rec = EpisodeRecord(n_segments=int(info["n_segments"]))
    rec.trajectory.append(info["pose"])

    def snap(caption: str) -> None:
        if record_frames:
            rec.frames.append(fpv_overlay(env.render(), env.observed_mask(), obs, caption))

    snap("start")
    while True:
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.total_reward += float(reward)
        rec.trajectory.append(info["pose"])
        end = info["end_reason"]
        snap(
            f"step {info['step']}  {describe_action(info['effective_action'])}  "
            f"reward {rec.total_reward:.0f}  alt {info['pose'][2]:.1f} m"
            + (f"  END {end}" if end else "")
        )
        if terminated or truncated:
            break
    rec.steps = int(info["step"])
    rec.end_reason = info["end_reason"]
    rec.coverage = float(info["coverage"])
    rec.segments_covered = int(info["segments_covered"])
    return rec
