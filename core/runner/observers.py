"""Watchers of the loop (drawing, streaming, retraining): told of each stage, never asked."""

from __future__ import annotations

from core.runner.types import Execution, Frame, LoopStep, Proposal


class LoopObserver:
    """Base with no-op hooks; subclasses override what they need.

    Hooks run on the loop's thread between stages, so they must be quick (hand work to
    another thread) and must not change the vehicle. ``on_step`` runs before the next
    proposal: weights loaded there propose from the next step on.
    """

    def on_start(self, frame: Frame, obs: object) -> None:
        """The episode has started on ``frame`` (``obs`` its patch grid)."""

    def on_frame(self, t: int, frame: Frame) -> None:
        """Step ``t`` will be proposed on ``frame``, just read (at the start, and right
        after each command): work on the image can begin before the proposal."""

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        """Step ``t`` has been proposed and waits for its decision."""

    def on_hold(self, t: int, reason: str) -> None:
        """Step ``t`` could not be settled; the vehicle was told to hold."""

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """Step ``step.t`` was recorded and executed."""

    def on_swap(self, t: int, checkpoint_id: int | None) -> None:
        """New weights propose from step ``t`` on."""

    def on_end(self, reason: str | None) -> None:
        """The episode is over, told once by the loop: its end reason when it ended, or
        the reason given to ``StepLoop.end`` when it was stopped first."""
