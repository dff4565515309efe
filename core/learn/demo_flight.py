"""One HITL episode flown to be watched: ``spar sim``'s learned-policy mode.

The loop is ``run_hitl_episode``'s (the paper's protocol); this module only watches it
through an ``EpisodeObserver`` and keeps what a viewer needs: FPV frames captioned with
who chose each step (the agent, or an override and why), the poses, and the steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from core.actions import describe_action
from core.buffer import HitlStep
from core.learn.rollout import EpisodeSummary, run_hitl_episode
from core.model import RiverNet
from core.overseer.scripted import OverseerDecision, ScriptedOverseer
from core.sim import RiverEnv
from core.sim.episode_media import fpv_overlay

# Caption colours (RGB) follow the map's: green the agent's action flew, red an override.
AGENT_CAPTION_RGB = (120, 235, 120)
OVERRIDE_CAPTION_RGB = (255, 90, 90)
UNSUPERVISED_CAPTION_RGB = (255, 255, 255)

Pose = tuple[float, float, float, float]


@dataclass
class DemoFlight:
    """A flown HITL episode: its steps and totals, frames and poses (reset pose first)."""

    steps: list[HitlStep]
    summary: EpisodeSummary
    frames: list[np.ndarray] = field(default_factory=list)
    trajectory: list[Pose] = field(default_factory=list)

    @property
    def overrides(self) -> list[bool]:
        """Per step: did the overseer's action fly instead of the agent's."""
        return [s.intervened for s in self.steps]


def step_caption(
    step: HitlStep,
    decision: OverseerDecision | None,
    info: dict[str, Any],
    total_reward: float,
) -> tuple[str, tuple[int, int, int]]:
    """The FPV caption of one step and its colour: who chose the motion, and why if overridden."""
    motion = describe_action(info["effective_action"])  # what flew, after the switches
    end = info["end_reason"] if step.done else None
    tail = f"  reward {total_reward:.0f}" + (f"  END {end}" if end else "")
    head = f"step {info['step']}  "
    if decision is not None and step.intervened:
        # The reason ('unsafe:Collision', 'inefficient:sway') is what a new user asks.
        why = decision.reason.replace(":", ": ")
        return head + f"override: {motion} ({why})" + tail, OVERRIDE_CAPTION_RGB
    colour = UNSUPERVISED_CAPTION_RGB if decision is None else AGENT_CAPTION_RGB
    return head + f"agent: {motion}" + tail + f"  alt {info['pose'][2]:.1f} m", colour


class _FlightRecorder:
    """An ``EpisodeObserver`` that renders each state and remembers the poses."""

    def __init__(self, env: RiverEnv, record_frames: bool) -> None:
        self.env = env
        self.record_frames = record_frames
        self.frames: list[np.ndarray] = []
        self.trajectory: list[Pose] = []
        self.total_reward = 0.0

    def _snap(self, caption: str, rgb: tuple[int, int, int], border: bool = False) -> None:
        if self.record_frames:
            env = self.env
            obs = env.current_observation()
            frame = fpv_overlay(env.render(), env.observed_mask(), obs, caption, rgb)
            if border:
                # One red caption among ten frames a second is easy to miss; a frame is not.
                h, w = frame.shape[:2]
                cv2.rectangle(frame, (1, 1), (w - 2, h - 2), OVERRIDE_CAPTION_RGB, 3)
            self.frames.append(frame)

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.trajectory.append(info["pose"])
        self._snap("start", UNSUPERVISED_CAPTION_RGB)

    def on_step(
        self, step: HitlStep, decision: OverseerDecision | None, info: dict[str, Any]
    ) -> None:
        self.total_reward += float(step.true_reward or 0.0)
        self.trajectory.append(info["pose"])
        caption, rgb = step_caption(step, decision, info, self.total_reward)
        self._snap(caption, rgb, border=step.intervened)


def fly_demo(
    env: RiverEnv,
    net: RiverNet,
    overseer: ScriptedOverseer | None,
    *,
    ic_seed: int,
    seed: int,
    greedy: bool = False,
    record_frames: bool = True,
) -> DemoFlight:
    """Fly ``net`` (under ``overseer`` if given) from the IC of ``ic_seed`` and record it.

    ``seed`` seeds the policy's sampling, so the same arguments fly the same episode.
    """
    recorder = _FlightRecorder(env, record_frames)
    steps, summary = run_hitl_episode(
        env, net, overseer, ic_seed=ic_seed, seed=seed, greedy=greedy, observer=recorder
    )
    return DemoFlight(steps, summary, recorder.frames, recorder.trajectory)
