"""Episodes flown to be watched: what ``spar sim`` writes as its MP4 and map.

The flight is ``core.runner.fly_episode`` on a ``sim_rig`` (for a learned policy the
paper's protocol); this module only watches it through a ``LoopObserver``
(``FlightRecorder``) and keeps what a viewer needs: FPV frames with a caption per step,
the poses, and the episode (``FlightRecorder.flight``). A learned policy's captions say
who chose each step (the agent, or an override and why: ``overseen_caption``); a
pilot's (``PILOTS``, flying in the policy's place) say what flew (``pilot_caption``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from core.actions import describe_action
from core.buffer import HitlStep
from core.overseer.scripted import OverseerDecision
from core.runner import (
    Episode,
    Execution,
    Frame,
    LoopObserver,
    LoopStep,
    Pilot,
    SimVehicle,
)
from core.runner.pilots import branchwise_random_pilot, scripted_pilot
from core.sim.episode_media import fpv_overlay

# Caption colours (RGB) follow the map's: green the agent's action flew, red an override.
AGENT_CAPTION_RGB = (120, 235, 120)
OVERRIDE_CAPTION_RGB = (255, 90, 90)
UNSUPERVISED_CAPTION_RGB = (255, 255, 255)

Pose = tuple[float, float, float, float]
RGB = tuple[int, int, int]
# A step's caption: its text, its colour and whether the frame gets a red border.
Caption = Callable[[LoopStep, Execution, float], tuple[str, RGB, bool]]
PILOTS = ("random", "scripted")  # ``spar sim --policy``'s pilots


@dataclass
class DemoFlight:
    """A flown HITL episode, its frames and its poses (reset pose first)."""

    episode: Episode
    frames: list[np.ndarray] = field(default_factory=list)
    trajectory: list[Pose] = field(default_factory=list)

    @property
    def steps(self) -> tuple[HitlStep, ...]:
        """The decided steps."""
        return self.episode.history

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


def overseen_caption(
    step: LoopStep, execution: Execution, total_reward: float
) -> tuple[str, RGB, bool]:
    """A learned policy's step: ``step_caption``, and a border on an override."""
    detail = step.decision.detail
    decision = detail if isinstance(detail, OverseerDecision) else None
    text, rgb = step_caption(step.hitl, decision, execution.info, total_reward)
    return text, rgb, step.hitl.intervened


def pilot_caption(
    step: LoopStep, execution: Execution, total_reward: float
) -> tuple[str, RGB, bool]:
    """A pilot's step: the motion that flew, the reward so far, the altitude, the end."""
    info = execution.info
    end = info["end_reason"]
    text = (
        f"step {info['step']}  {describe_action(info['effective_action'])}  "
        f"reward {total_reward:.0f}  alt {info['pose'][2]:.1f} m" + (f"  END {end}" if end else "")
    )
    return text, UNSUPERVISED_CAPTION_RGB, False


def make_pilot(name: str, seed: int) -> Pilot:
    """``random`` (each branch uniformly, seeded) or ``scripted`` (river centring)."""
    if name == "random":
        return branchwise_random_pilot(np.random.default_rng(seed))
    if name == "scripted":
        return scripted_pilot()
    raise ValueError(f"unknown pilot {name!r}; choose one of: {', '.join(PILOTS)}")


class FlightRecorder(LoopObserver):
    """Renders each state of a simulated flight (optionally) and remembers the poses.

    ``caption`` words each step's frame (``overseen_caption`` or ``pilot_caption``).
    """

    def __init__(
        self, vehicle: SimVehicle, record_frames: bool, caption: Caption = overseen_caption
    ) -> None:
        self.vehicle = vehicle
        self.record_frames = record_frames
        self.caption = caption
        self.frames: list[np.ndarray] = []
        self.trajectory: list[Pose] = []
        self.total_reward = 0.0

    def _snap(self, caption: str, rgb: tuple[int, int, int], border: bool = False) -> None:
        if self.record_frames:
            env = self.vehicle.env
            obs = env.current_observation()
            frame = fpv_overlay(env.render(), env.observed_mask(), obs, caption, rgb)
            if border:
                # One red caption among ten frames a second is easy to miss; a frame is not.
                h, w = frame.shape[:2]
                cv2.rectangle(frame, (1, 1), (w - 2, h - 2), OVERRIDE_CAPTION_RGB, 3)
            self.frames.append(frame)

    def on_start(self, frame: Frame, obs: object) -> None:
        """The reset pose, and the start frame."""
        self.trajectory.append(self.vehicle.info["pose"])
        self._snap("start", UNSUPERVISED_CAPTION_RGB)

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """The step's pose, and its captioned frame."""
        self.total_reward += float(step.hitl.true_reward or 0.0)
        self.trajectory.append(execution.info["pose"])
        text, rgb, border = self.caption(step, execution, self.total_reward)
        self._snap(text, rgb, border=border)

    def flight(self, episode: Episode) -> DemoFlight:
        """``episode`` (the one this recorder watched) with its frames and poses."""
        return DemoFlight(episode, self.frames, self.trajectory)
