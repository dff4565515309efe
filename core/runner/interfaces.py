"""The parts of the step loop, each swappable: frames, segmentation, decisions, vehicle, record.

The simulator implements both ``FrameSource`` and ``Vehicle`` (``SimVehicle``); a real
drone pairs a video source with a MAVLink vehicle. Deciders are the browser gate, the
scripted overseer or nobody. The recorder is handed in by whoever runs the loop (the
server passes the store's), so core never imports storage or server.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from core.actions import Action
from core.buffer import HitlStep
from core.runner.types import Decision, Execution, Frame, Hold, LoopStep, Proposal


class FrameSource(Protocol):
    """Where camera frames come from; ``read`` gives the freshest one."""

    def read(self) -> Frame:
        """The newest frame (never a stale buffered one)."""
        ...


class Segmenter(Protocol):
    """Turns a frame into a (128, 128) water mask in [0, 1]."""

    name: str

    def segment(self, frame: Frame) -> np.ndarray:
        """The water mask of ``frame``, (128, 128) float32 or bool."""
        ...


@runtime_checkable
class Previewing(Protocol):
    """A vehicle that can say exactly what an action will do before it is sent (a simulator)."""

    def preview(self, action: Action) -> Execution:
        """The execution ``execute(action)`` will return, without committing it."""
        ...


class Vehicle(Protocol):
    """What moves: the simulator's kinematics or a drone behind MAVLink."""

    def execute(self, action: Action) -> Execution:
        """Carry out one executed action and report what happened."""
        ...

    def hold(self, reason: str) -> None:
        """Stop moving and stay (hover) until the next command."""
        ...


class DecisionRequest(Protocol):
    """What a decider is asked about: the step, its proposal and the episode so far."""

    @property
    def t(self) -> int:
        """The step index."""
        ...

    @property
    def obs(self) -> np.ndarray:
        """(256,) patch grid the proposal came from."""
        ...

    @property
    def proposal(self) -> Proposal:
        """The policy's proposal."""
        ...

    @property
    def history(self) -> Sequence[HitlStep]:
        """The episode's decided steps so far."""
        ...


@runtime_checkable
class Decider(Protocol):
    """Settles a proposal: approve, override, or hold (no answer)."""

    def decide(self, request: DecisionRequest) -> Decision | Hold:
        """Block until the step is settled or must be held."""
        ...


class StepSink(Protocol):
    """Makes a decided step durable; ``record`` returns only once it is."""

    def record(self, step: LoopStep) -> None:
        """Store ``step`` (raising stops the loop before the command is sent)."""
        ...
