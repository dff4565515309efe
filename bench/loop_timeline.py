"""The learning-loop benchmarks' pieces in the step loop (``bench/loop.py`` and
``bench/loop_fast.py``): the scripted overseer paced like the console's auto mode, and the
timeline of when each step ended, each proposal was ready and which steps swapped."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from core.runner import LoopObserver, ScriptedDecider
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, Execution, Frame, LoopStep, Proposal


class PacedDecider:
    """The scripted overseer, one decision per 1/``hz`` s (the console's auto mode)."""

    def __init__(self, inner: ScriptedDecider, hz: float) -> None:
        self.inner = inner
        self.period_s = 1.0 / hz
        self.next_at = time.monotonic()

    def decide(self, request: DecisionRequest) -> Decision:
        self.next_at = max(self.next_at + self.period_s, time.monotonic())
        time.sleep(max(0.0, self.next_at - time.monotonic()))
        return self.inner.decide(request)


@dataclass
class Timeline(LoopObserver):
    """When each step ended, each proposal was ready, and which steps swapped weights."""

    step_end: dict[int, float] = field(default_factory=dict)
    proposed: dict[int, tuple[float, int | None]] = field(default_factory=dict)
    swapped: set[int] = field(default_factory=set)
    # perf_counter - wall clock: the store's timestamps are wall-clock ones.
    wall_offset: float = field(default_factory=lambda: time.perf_counter() - time.time())

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        self.step_end[step.t] = time.perf_counter()

    def on_swap(self, t: int, checkpoint_id: int | None) -> None:
        self.swapped.add(t)

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        self.proposed.setdefault(t, (time.perf_counter(), proposal.checkpoint_id))

    def gaps_ms(self) -> tuple[list[float], list[float]]:
        """(step end -> next proposal) in ms, for swap steps and for the others."""
        swap: list[float] = []
        plain: list[float] = []
        for t, (at, _) in self.proposed.items():
            if t - 1 in self.step_end:
                gap = (at - self.step_end[t - 1]) * 1e3
                (swap if t in self.swapped else plain).append(gap)
        return swap, plain


@dataclass
class TriggerTimes:
    """Job id -> when the N-th step that queued it ended (the online notice)."""

    timeline: Timeline
    at: dict[int, float] = field(default_factory=dict)

    def note(self, job_id: int, t: int) -> None:
        self.at[job_id] = self.timeline.step_end[t]
