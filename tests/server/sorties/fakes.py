"""Stand-ins for the sortie's surroundings: a hub that records what it is told to send,
an executor that runs each job when the test says, and a flight (frames and vehicle, and
a decider) that ends when told."""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any

import numpy as np

from core.actions import Action
from core.end_reasons import EndReason
from core.runner import Decision, DecisionOrigin, Execution, Frame, Hold
from core.runner.interfaces import DecisionRequest
from server.sorties.hub import SortieHub


class RecordingHub(SortieHub):
    """A hub with ``viewers`` pretend viewers that keeps every message it publishes."""

    def __init__(self, viewers: int = 0) -> None:
        loop = asyncio.new_event_loop()
        super().__init__(loop)
        loop.close()  # never called: this hub delivers nothing, it keeps what it is given
        self.viewers = viewers
        self.messages: list[dict[str, Any]] = []
        self.frames: list[tuple[int, int, bytes]] = []

    @property
    def n_viewers(self) -> int:
        return self.viewers

    def publish_json(self, message: dict[str, Any]) -> None:
        self.messages.append(message)

    def publish_frame(self, kind: int, t: int, payload: bytes) -> None:
        self.frames.append((kind, t, payload))

    def of_type(self, kind: str) -> list[dict[str, Any]]:
        """The messages of one ``type``, in the order published."""
        return [m for m in self.messages if m["type"] == kind]


class HeldExecutor(Executor):
    """Keeps submitted jobs until ``run_all`` (a media pool that has not got to them)."""

    def __init__(self) -> None:
        self.jobs: list[Callable[[], None]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        self.jobs.append(lambda: fn(*args, **kwargs))
        return Future()

    def run_all(self) -> None:
        jobs, self.jobs = self.jobs, []
        for job in jobs:
            job()


def water_mask(water_from_col: int = 64) -> np.ndarray:
    """A (128, 128) ground-truth mask: water right of a column."""
    mask = np.zeros((128, 128), dtype=bool)
    mask[:, water_from_col:] = True
    return mask


def camera_frame(t: int, water_from_col: int = 64) -> Frame:
    """A small frame with an image and the ground truth of ``water_mask``."""
    rgb = np.zeros((48, 64, 3), dtype=np.uint8)
    rgb[:, :, 2] = 200
    return Frame(t=t, truth_mask=water_mask(water_from_col), rgb=rgb)


class Track:
    """Frames and vehicle of a flight that ends with ``end`` after ``steps`` steps; each
    frame read has its water one column further right (so a test can tell them apart)."""

    def __init__(self, steps: int, end: EndReason = EndReason.SUCCESS) -> None:
        self.steps = steps
        self.end = end
        self.read_frames: list[Frame] = []
        self.executed: list[Action] = []
        self.holds: list[str] = []
        self.fail_with: Exception | None = None

    def read(self) -> Frame:
        frame = camera_frame(len(self.read_frames), water_from_col=10 + len(self.read_frames))
        self.read_frames.append(frame)
        return frame

    def execute(self, action: Action) -> Execution:
        if self.fail_with is not None:
            raise self.fail_with
        self.executed.append(action)
        done = len(self.executed) >= self.steps
        return Execution(
            1.0, terminated=done, truncated=False, end_reason=self.end if done else None
        )

    def hold(self, reason: str) -> None:
        self.holds.append(reason)


class Answers:
    """A decider answering from a script (holds or decisions), then approving."""

    def __init__(self, *answers: Decision | Hold) -> None:
        self.answers = deque(answers)

    def decide(self, request: DecisionRequest) -> Decision | Hold:
        return self.answers.popleft() if self.answers else Decision(origin=DecisionOrigin.AUTO)
