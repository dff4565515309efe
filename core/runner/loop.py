"""The one step loop (ARCHITECTURE.md): frame -> segment -> patchify -> propose -> decide ->
record (durable before the command) -> execute. Everything that flies uses it: the
console's sorties, the evaluations and the paper benchmark (through
``core.runner.episode.fly_episode``) and the vehicle links.

The loop tells its observers of the end itself (``on_end``: the episode's end reason when
it ended, or the reason given to ``end`` when whoever runs it stopped it first), and it
knows the observation the episode ended in (``final_obs``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from core.actions import NOOP, Action
from core.buffer import HitlStep
from core.perception.patchify import patchify_mask
from core.runner.interfaces import Decider, FrameSource, Previewing, Segmenter, StepSink, Vehicle
from core.runner.observers import LoopObserver
from core.runner.policy_slot import PolicySlot
from core.runner.types import (
    Decision,
    Execution,
    Frame,
    Hold,
    LoopStep,
    Proposal,
    StepTiming,
    hitl_step,
)


class LoopStateError(RuntimeError):
    """The loop was driven out of order (a step before start, or after the end)."""


@dataclass(frozen=True)
class StepRequest:
    """What the decider sees (``core.runner.interfaces.DecisionRequest``)."""

    t: int
    obs: np.ndarray
    proposal: Proposal
    history: Sequence[HitlStep]
    frame: Frame
    offered_at: float  # time.monotonic() when the proposal was ready


@dataclass
class _Pending:
    frame: Frame
    mask: np.ndarray
    obs: np.ndarray
    proposal: Proposal
    h: torch.Tensor
    offered_at: float
    swapped: bool


@dataclass(frozen=True)
class Held:
    """``StepLoop.step`` could not settle the step; it stays pending."""

    t: int
    reason: str


@dataclass(frozen=True)
class Stepped:
    """``StepLoop.step`` recorded and executed a step."""

    step: LoopStep
    execution: Execution


@dataclass
class StepLoop:
    """One episode of the loop; ``step()`` advances one decided step (or reports a hold).

    A held step keeps its proposal (and the GRU state it came with) and is offered again by
    the next ``step()`` call: holding never re-samples, so what the overseer saw is what
    gets decided. ``seed`` seeds the policy's sampling (one uniform per branch per step).
    """

    frames: FrameSource
    segmenter: Segmenter
    policy: PolicySlot
    decider: Decider
    vehicle: Vehicle
    sink: StepSink | None = None
    observers: list[LoopObserver] = field(default_factory=list)
    greedy: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        self._gen = torch.Generator().manual_seed(int(self.seed))
        self._h: torch.Tensor | None = None
        self._prev: Action = NOOP
        self._t = 0
        self._frame: Frame | None = None
        self._pending: _Pending | None = None
        self._done = False
        self._ended = False
        self._final_obs: np.ndarray | None = None
        self.history: list[HitlStep] = []
        self.last_execution: Execution | None = None
        self.interventions = 0

    @property
    def t(self) -> int:
        """Index of the next step to be decided."""
        return self._t

    @property
    def done(self) -> bool:
        """The episode has ended."""
        return self._done

    @property
    def ended(self) -> bool:
        """The episode ended or was stopped: observers have heard ``on_end``."""
        return self._ended

    @property
    def final_obs(self) -> np.ndarray | None:
        """(256,) patch grid of the state the episode ended in; None until it ends (and for
        a loop stopped before its end).

        Segmented from one more frame of the source, read on first access (a loop nobody
        asks never pays for it): ask before the vehicle moves on.
        """
        if not self._done:
            return None
        if self._final_obs is None:
            self._final_obs = self._observe(self.frames.read())[1]
        return self._final_obs

    def end(self, reason: str | None) -> None:
        """End the loop: observers hear ``on_end(reason)`` once, and no step follows.

        The loop calls it itself when the episode ends; whoever runs it calls it to stop
        before that (a sortie stopped, a step budget spent). A loop that has ended
        already is left as it is. Call it from the thread that steps the loop.
        """
        if self._ended:
            return
        self._ended = True
        # Every observer hears the end (the sink flushes, the map marks the sortie ended)
        # even when one of them fails; the first failure is raised once all were told.
        failure: BaseException | None = None
        for o in self.observers:
            try:
                o.on_end(reason)
            except Exception as exc:  # re-raised below, once the others were told
                failure = failure or exc
        if failure is not None:
            raise failure

    @property
    def pending_proposal(self) -> Proposal | None:
        """The proposal waiting for a decision, if any."""
        return self._pending.proposal if self._pending is not None else None

    def start(self, frame: Frame | None = None) -> Frame:
        """Begin with ``frame`` (a vehicle that was just reset) or the source's next frame."""
        self._frame = frame if frame is not None else self.frames.read()
        for o in self.observers:
            o.on_frame(self._t, self._frame)
        obs = self._observe(self._frame)[1]
        for o in self.observers:
            o.on_start(self._frame, obs)
        return self._frame

    def step(self) -> Stepped | Held:
        """Propose (or re-offer the held proposal), decide, record, then execute."""
        if self._frame is None:
            raise LoopStateError("call start() before step()")
        if self._ended:
            raise LoopStateError("the episode has ended")
        pending = self._pending or self._propose(self._frame)
        self._pending = pending
        request = StepRequest(
            self._t, pending.obs, pending.proposal, self.history, pending.frame, pending.offered_at
        )
        outcome = self.decider.decide(request)
        decided_at = time.monotonic()
        if isinstance(outcome, Hold):
            self.vehicle.hold(outcome.reason)
            for o in self.observers:
                o.on_hold(self._t, outcome.reason)
            return Held(self._t, outcome.reason)
        return self._settle(pending, outcome, decided_at)

    def run(self, max_steps: int | None = None) -> list[HitlStep]:
        """Step until the episode ends (every hold is retried at once: for deciders that
        never hold, such as the scripted overseer); returns the buffer records."""
        n = 0
        while not self._ended and (max_steps is None or n < max_steps):
            if isinstance(self.step(), Stepped):
                n += 1
        return self.history

    # ------------------------------------------------------------------ stages
    def _observe(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        mask = self.segmenter.segment(frame)
        frame.segmentation = mask
        obs = patchify_mask(np.asarray(mask)).reshape(-1).astype(np.uint8)  # (256,)
        return mask, obs

    def _propose(self, frame: Frame) -> _Pending:
        swapped = self.policy.swap_pending()
        if swapped:
            for o in self.observers:
                o.on_swap(self._t, self.policy.checkpoint_id)
        mask, obs = self._observe(frame)
        proposal, h = self.policy.propose(
            obs, self._prev, self._h, greedy=self.greedy, generator=self._gen
        )
        pending = _Pending(frame, mask, obs, proposal, h, time.monotonic(), swapped)
        if self.sink is not None and isinstance(self.vehicle, Previewing):
            # An approval is the common answer: its outcome is ready before it comes.
            self.vehicle.preview(proposal.action)
        for o in self.observers:
            o.on_proposal(self._t, frame, proposal)
        return pending

    def _settle(self, pending: _Pending, decision: Decision, decided_at: float) -> Stepped:
        executed = decision.executed(pending.proposal)
        # Only a record needs the outcome before the command; a loop without one (the
        # benchmarks) skips the preview's snapshot and restore.
        vehicle = self.vehicle
        predicted = (
            vehicle.preview(executed)
            if self.sink is not None and isinstance(vehicle, Previewing)
            else None
        )
        record = LoopStep(
            t=self._t,
            frame=pending.frame,
            mask=pending.mask,
            obs=pending.obs,
            proposal=pending.proposal,
            decision=decision,
            executed=executed,
            outcome=predicted,
            hitl=hitl_step(pending.obs, pending.proposal, decision, predicted),
            timing=StepTiming(pending.offered_at, decision.taken_at or decided_at),
        )
        if self.sink is not None:
            self.sink.record(record)  # durable before the command
        record.timing.recorded_at = time.monotonic()
        record.timing.commanded_at = time.monotonic()
        execution = self.vehicle.execute(executed)
        if predicted is None:
            hitl = hitl_step(pending.obs, pending.proposal, decision, execution)
            record = replace(record, outcome=execution, hitl=hitl)
        self.history.append(record.hitl)
        self.interventions += decision.overseer_intervened
        self.last_execution = execution
        self._h, self._prev = pending.h, executed
        self._pending = None
        self._t += 1
        self._done = execution.done
        if not self._done:
            self._frame = self.frames.read()
            for o in self.observers:
                o.on_frame(self._t, self._frame)
        for o in self.observers:
            o.on_step(record, execution)
        if self._done:
            reason = execution.end_reason
            self.end(str(reason) if reason is not None else None)
        return Stepped(record, execution)
