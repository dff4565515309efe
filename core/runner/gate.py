"""The decision gate between the loop and the people deciding in the browser.

Modes (the console's): **gate**, every step waits for the overseer (the paper's
protocol); **veto**, the proposal executes once a window runs out unless the overseer
acts (any key stops the countdown); **auto** is not decided here (the scripted overseer
decides, ``ScriptedDecider``). Safety: with no overseer present, on a decision timeout
or on e-stop the step is *held*, never executed, and stays open for a later decision.

Concurrency: the loop's thread blocks in ``decide``; decisions arrive from the server's
threads through ``submit``. A decision names its step; one for a step that is not the
open one (late, early, duplicate) raises ``DecisionConflictError`` and is never applied,
and of two racing on the open step exactly one wins (both go through one lock).

Veto stops are never refused for being late: the overseer's page shows a step some time
after the gate opened it, and at a short window the gate may be a step or two further on.
A countdown stop therefore stops the step that is open when it arrives, whatever step the
page showed; with none open (between two steps, or a held step between its tries) the
next step to open waits for the overseer. A late (or early) decision is not applied to a
step the overseer has not seen: it stops that step's countdown the same way, so the step
waits to be offered again. A stopped step stays stopped through its holds and retries.

Queries (``demonstrate``, asked by ``core.runner.querying.QueryingDecider``): the step
opens as a query, its proposal hidden, and waits for ``answer``: one of the distinct
motions the vehicle flies (``core.actions.distinct_motions``), which flies and is a
label, or "can't tell" (a skip: no label), after which the step is decided as usual
(proposal shown; in veto mode with a fresh countdown). A query has no countdown: in veto
mode too the vehicle holds until it is answered, and past the decision timeout it holds
as a gate step does. Approving or overriding a query, answering a step that is not one,
or a motion outside the set is refused and changes nothing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from core.actions import Action, ActionSwitches, distinct_motions, validate_action
from core.queries.types import QueryAnswer, QueryAsk, QueryResult
from core.runner.gate_types import (
    HOLD_CLOSED,
    HOLD_ESTOP,
    HOLD_NO_OVERSEER,
    HOLD_TIMEOUT,
    CountdownStop,
    DecisionConflictError,
    GateMode,
    NotAQueryError,
    OpenStep,
)
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, DecisionOrigin, Hold

__all__ = [
    "HOLD_CLOSED",
    "HOLD_ESTOP",
    "HOLD_NO_OVERSEER",
    "HOLD_TIMEOUT",
    "CountdownStop",
    "DecisionConflictError",
    "DecisionGate",
    "GateMode",
    "NotAQueryError",
    "OpenStep",
]


class DecisionGate:
    """Browser decisions for one sortie (implements ``core.runner.interfaces.Decider``)."""

    def __init__(
        self,
        mode: GateMode = GateMode.GATE,
        *,
        decision_timeout_s: float = 30.0,
        veto_window_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        switches: ActionSwitches | None = None,
    ) -> None:
        if mode == GateMode.AUTO:
            raise ValueError("auto mode is decided by the scripted overseer, not by a gate")
        if not decision_timeout_s > 0 or not veto_window_s > 0:
            raise ValueError("the decision timeout and the veto window must be positive")
        self.mode = mode
        self.decision_timeout_s = float(decision_timeout_s)
        self.veto_window_s = float(veto_window_s)
        self._clock = clock
        self._cond = threading.Condition()
        self._open: OpenStep | None = None
        self._decision: Decision | None = None
        self._stop_next = False  # a stop arrived with no step open: the next one waits
        self._stopped_t: int | None = None  # the step whose countdown the overseer stopped
        self._human_t: int | None = None  # the last step an overseer decided
        self._present = 0
        self._suspended: str | None = None
        self._closed = False
        self._held_t: int | None = None
        # What a query may be answered with: the motions the vehicle flies.
        self.motions: tuple[Action, ...] = tuple(distinct_motions(switches or ActionSwitches()))
        self._skip: QueryResult | None = None  # the open query was skipped ("can't tell")
        self._skipped: QueryResult | None = None  # a skipped query whose step is undecided
        self._answered_t: int | None = None  # the last step whose query was answered
        # Told (under the gate's lock, so keep it quick) each time a step opens: only
        # from then on can a decision for it be taken, so that is when to show it.
        self.on_open: Callable[[OpenStep], None] | None = None
        # Told (under the lock too) each time a countdown stop takes effect, so that the
        # stop reaches the viewers after the proposal of the step it stopped.
        self.on_stop: Callable[[CountdownStop], None] | None = None

    # ------------------------------------------------------------- overseers
    def overseer_joined(self) -> None:
        """A controlling overseer's connection opened."""
        with self._cond:
            self._present += 1
            self._cond.notify_all()

    def overseer_left(self) -> None:
        """A controlling overseer's connection closed."""
        with self._cond:
            self._present = max(0, self._present - 1)
            self._cond.notify_all()

    def set_presence(self, connections: int) -> None:
        """How many connections the controlling overseer has open (after a handover)."""
        with self._cond:
            self._present = max(0, int(connections))
            self._cond.notify_all()

    @property
    def overseer_present(self) -> bool:
        """Whether a controlling overseer is connected."""
        return self._present > 0

    @property
    def open_step(self) -> OpenStep | None:
        """The step awaiting a decision, if any."""
        return self._open

    @property
    def stop_pending(self) -> bool:
        """A countdown stop came with no step open: the next step to open will wait."""
        return self._stop_next

    def suspend(self, reason: str = HOLD_ESTOP) -> None:
        """Hold at once (e-stop, pause): the open step and every later one are held with
        ``reason`` until ``resume``."""
        with self._cond:
            self._suspended = reason
            self._cond.notify_all()

    def resume(self) -> None:
        """Lift a suspension; decisions are taken again."""
        with self._cond:
            self._suspended = None
            self._cond.notify_all()

    def close(self) -> None:
        """The sortie is stopping: release a waiting ``decide`` with a hold."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    # -------------------------------------------------------------- deciding
    def decide(self, request: DecisionRequest) -> Decision | Hold:
        """Block until the overseer settles step ``request.t``, the veto window passes, or
        the step must be held."""
        with self._cond:
            now = self._clock()
            retry = self._held_t == request.t
            veto = self.mode == GateMode.VETO
            stopped = veto and (self._stop_next or self._stopped_t == request.t)
            if stopped:  # a stop that came between steps, or a stopped step's retry
                self._stop_next, self._stopped_t = False, request.t
            self._decision = None
            self._open = OpenStep(
                t=request.t,
                mode=self.mode,
                offered_at=now,
                countdown_ends_at=now + self.veto_window_s if veto and not stopped else None,
                decision_deadline=now + self.decision_timeout_s,
                countdown_stopped=stopped,
            )
            if self._closed or self._suspended:
                return self._hold(request.t, HOLD_CLOSED if self._closed else self._suspended)
            if self.on_open is not None:
                self.on_open(self._open)
            if not self._present and not retry:
                # Nobody is watching: hold now; the retry waits (no spinning on holds).
                return self._hold(request.t, HOLD_NO_OVERSEER)
            while True:
                if self._decision is not None:
                    decision, self._open = self._decision, None
                    self._held_t = None
                    return decision
                if self._closed or self._suspended:
                    return self._hold(request.t, HOLD_CLOSED if self._closed else self._suspended)
                now = self._clock()
                open_step = self._open
                assert open_step is not None
                if open_step.countdown_ends_at is not None:
                    if not self._present:
                        return self._hold(request.t, HOLD_NO_OVERSEER)
                    if now >= open_step.countdown_ends_at:
                        self._open, self._held_t = None, None
                        return Decision(
                            origin=DecisionOrigin.TIMEOUT,
                            latency_ms=(now - open_step.offered_at) * 1e3,
                        )
                    wait = open_step.countdown_ends_at - now
                else:
                    if now >= open_step.decision_deadline:
                        reason = HOLD_TIMEOUT if self._present else HOLD_NO_OVERSEER
                        return self._hold(request.t, reason)
                    wait = open_step.decision_deadline - now
                self._cond.wait(timeout=wait)

    def _hold(self, t: int, reason: str | None) -> Hold:
        self._held_t = t
        self._open = None
        return Hold(reason or HOLD_ESTOP)

    def submit(
        self,
        t: int,
        *,
        human_action: Sequence[int] | None,
        label: float = 0.0,
        user_id: int | None = None,
        received_at: float | None = None,
    ) -> Decision:
        """Approve (``human_action`` None) or override step ``t``; the winning decision.

        ``received_at`` (the gate's clock) is when the decision reached the server, if
        known: it is when the decision counts as taken (latency, and the start of the
        decision -> command budget), not when this call got to it.
        Raises ``DecisionConflictError`` when step ``t`` is not the one awaiting a decision
        (late, early, duplicate, or lost to a racing overseer); it is not applied then. In
        veto mode a late or early one also stops the countdown of the step that is open
        (or of the next one), as a key press would: that step waits to be seen and decided.
        """
        action: Action | None = validate_action(human_action) if human_action is not None else None
        with self._cond:
            open_step = self._open
            if open_step is not None and open_step.is_query and open_step.t == t:
                raise DecisionConflictError(
                    f"step {t} is a query: answer it with a motion or can't tell"
                    " (its proposal is hidden until then)"
                )
            if open_step is None or open_step.t != t or self._decision is not None:
                reason = self._conflict_reason(t)
                if self.mode != GateMode.VETO or self._human_t == t:
                    # Gate mode waits anyway; a duplicate of a decision taken stops nothing.
                    raise DecisionConflictError(reason)
                stop = self._stop(t)
                waits = f"step {stop.t}" if stop.t is not None else "the next step"
                raise DecisionConflictError(
                    f"{reason}: not applied; {waits} waits for you (countdown stopped)", stop
                )
            now = self._clock()
            if received_at is not None:
                # Never before the step opened (a client cannot decide what it has not seen).
                now = max(min(received_at, now), open_step.offered_at)
            self._decision = Decision(
                origin=DecisionOrigin.HUMAN,
                human_action=action,
                label=float(label),
                decided_by=user_id,
                latency_ms=(now - open_step.offered_at) * 1e3,
                taken_at=now,
            )
            self._human_t = t
            self._cond.notify_all()
            return self._decision

    def stop_countdown(self, seen_t: int | None = None) -> CountdownStop:
        """Veto mode: the overseer is acting; the open step waits for their decision.

        Never refused: it stops the step open now, whatever step ``seen_t`` the page
        showed; with none open the next step to open waits. Gate mode: every step waits
        anyway, nothing changes.
        """
        with self._cond:
            if self.mode != GateMode.VETO:
                return CountdownStop(seen_t, self._open if self._decision is None else None)
            return self._stop(seen_t)

    def _stop(self, seen_t: int | None) -> CountdownStop:
        """Stop the open step's countdown, or the next step's (caller holds the lock)."""
        open_step = self._open
        if open_step is not None and open_step.is_query and self._decision is None:
            # A query has no countdown to stop; its step, once skipped, gets a fresh one.
            # Viewers are not told: the stop's message would show the hidden proposal.
            return CountdownStop(seen_t, open_step)
        if open_step is None or self._decision is not None:
            # Between two steps (or the open one is decided and about to fly): the next
            # step to open, a held step's retry included, starts without a countdown.
            self._stop_next = True
            stop = CountdownStop(seen_t, None)
        else:
            if not open_step.countdown_stopped:
                open_step = replace(open_step, countdown_ends_at=None, countdown_stopped=True)
                self._open, self._stopped_t = open_step, open_step.t
                self._cond.notify_all()
            stop = CountdownStop(seen_t, open_step)
        if self.on_stop is not None:
            self.on_stop(stop)
        return stop

    def _conflict_reason(self, t: int) -> str:
        open_step = self._open
        if open_step is None:
            return f"step {t} is not awaiting a decision (no step is open)"
        if open_step.t != t:
            return f"step {t} is not awaiting a decision (step {open_step.t} is)"
        return f"step {t} was already decided"

    # --------------------------------------------------------------- queries
    def demonstrate(self, request: DecisionRequest, ask: QueryAsk) -> Decision | Hold:
        """Ask the overseer to demonstrate step ``request.t`` (proposal hidden): the answered
        Decision, a Hold (timeout, no overseer, e-stop; a retry asks again), or after a skip
        the step decided as usual, its Decision carrying the skipped query."""
        with self._cond:
            skipped = self._skipped
            if skipped is None or skipped.ask.t != request.t:
                outcome = self._ask(request, ask)
                if not isinstance(outcome, QueryResult):
                    return outcome
                self._skipped = skipped = outcome
        decision = self.decide(request)  # skipped: shown and decided like any step
        if isinstance(decision, Hold):
            return decision  # the retry goes straight to deciding: no second ask
        with self._cond:
            self._skipped = None
        return replace(decision, query=skipped)

    def _ask(self, request: DecisionRequest, ask: QueryAsk) -> Decision | Hold | QueryResult:
        """Open step ``request.t`` as a query and wait (caller holds the lock): the answer,
        the skip, or a hold."""
        now = self._clock()
        retry = self._held_t == request.t
        self._decision, self._skip = None, None
        self._open = open_step = OpenStep(
            t=request.t,
            mode=self.mode,
            offered_at=now,
            countdown_ends_at=None,  # a query stops the countdown: the vehicle waits
            decision_deadline=now + self.decision_timeout_s,
            query=ask,
            motions=self.motions,
        )
        if self._closed or self._suspended:
            return self._hold(request.t, HOLD_CLOSED if self._closed else self._suspended)
        if self.on_open is not None:
            self.on_open(open_step)
        if not self._present and not retry:
            return self._hold(request.t, HOLD_NO_OVERSEER)
        while True:
            outcome: Decision | QueryResult | None = self._decision or self._skip
            if outcome is not None:
                self._open, self._held_t, self._skip = None, None, None
                return outcome
            if self._closed or self._suspended:
                return self._hold(request.t, HOLD_CLOSED if self._closed else self._suspended)
            now = self._clock()
            if now >= open_step.decision_deadline:
                return self._hold(request.t, HOLD_TIMEOUT if self._present else HOLD_NO_OVERSEER)
            self._cond.wait(timeout=open_step.decision_deadline - now)

    def answer(
        self,
        t: int,
        *,
        motion: Sequence[int] | None,
        user_id: int | None = None,
        received_at: float | None = None,
    ) -> QueryResult:
        """Answer the open query of step ``t``: ``motion`` (one of ``motions``) flies and is
        a label; None is "can't tell" (no label; the step is then decided as usual).

        Raises ``DecisionConflictError`` when step ``t`` is not open (late, early, or its
        query already answered) and ``NotAQueryError`` when the open step is no query or
        the motion is not one the vehicle flies; nothing is applied then.
        """
        action = validate_action(motion) if motion is not None else None
        with self._cond:
            open_step = self._open
            settled = self._decision is not None or self._skip is not None
            if open_step is None or open_step.t != t or settled or self._answered_t == t:
                if self._answered_t == t:
                    raise DecisionConflictError(f"the query of step {t} was already answered")
                raise DecisionConflictError(self._conflict_reason(t))
            if open_step.query is None:
                raise NotAQueryError(f"step {t} is not a query: approve or override it")
            if action is not None and action not in open_step.motions:
                raise NotAQueryError(
                    f"{list(action)} is not a motion this vehicle flies; answer one of"
                    f" {[list(m) for m in open_step.motions]} or can't tell"
                )
            now = self._clock()
            if received_at is not None:
                now = max(min(received_at, now), open_step.offered_at)
            latency = (now - open_step.offered_at) * 1e3
            answer = QueryAnswer.SKIPPED if action is None else QueryAnswer.DEMONSTRATED
            result = QueryResult(open_step.query, answer, latency)
            self._answered_t = t
            if action is None:
                self._skip = result
            else:
                self._decision = Decision(
                    origin=DecisionOrigin.HUMAN,
                    human_action=action,
                    decided_by=user_id,
                    latency_ms=latency,
                    taken_at=now,
                    query=result,
                )
                self._human_t = t
            self._cond.notify_all()
            return result
