"""What the decision gate shows and refuses: modes, the open step, stops, conflicts, holds."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from core.actions import Action
from core.queries.types import QueryAsk


class GateMode(StrEnum):
    """How a sortie's steps are decided."""

    GATE = "gate"
    VETO = "veto"
    AUTO = "auto"


@dataclass(frozen=True)
class OpenStep:
    """The step waiting for a decision, as the console shows it."""

    t: int
    mode: GateMode
    offered_at: float  # monotonic seconds
    countdown_ends_at: float | None  # veto mode, while the countdown runs (monotonic)
    decision_deadline: float  # monotonic seconds; past it the vehicle holds
    countdown_stopped: bool = False  # veto mode: the overseer stopped it; waits like gate mode
    # A query (``core.queries``): the overseer demonstrates one of ``motions``; the
    # proposal stays hidden from the page until they answered (no anchoring).
    query: QueryAsk | None = None
    motions: tuple[Action, ...] = ()

    @property
    def is_query(self) -> bool:
        return self.query is not None


@dataclass(frozen=True)
class CountdownStop:
    """What a countdown stop (or a decision that came too late) did."""

    seen_t: int | None  # the step the overseer's page showed, if it said
    step: OpenStep | None  # the open step, now waiting; None: the next one to open waits

    @property
    def t(self) -> int | None:
        """The step whose countdown is stopped (None: the next step to open)."""
        return self.step.t if self.step is not None else None


class DecisionConflictError(Exception):
    """A decision for a step that is not awaiting one (late, early or already decided).

    ``stop`` says which countdown the refused decision stopped (veto mode, a decision for a
    step that already flew or is not open yet), None when it stopped none (a duplicate, gate
    mode)."""

    def __init__(self, message: str, stop: CountdownStop | None = None) -> None:
        super().__init__(message)
        self.stop = stop


class NotAQueryError(ValueError):
    """A query answer that cannot be taken: the open step is no query, or the motion is
    not one the vehicle flies under the switches. Nothing is applied."""


HOLD_NO_OVERSEER = "no overseer connected"
HOLD_TIMEOUT = "decision timeout"
HOLD_ESTOP = "e-stop"
HOLD_CLOSED = "sortie stopping"
