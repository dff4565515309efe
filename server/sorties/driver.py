"""The thread that flies a live sortie's step loop, as far as the sortie's state lets it.

``SortieDriver`` waits while the sortie is ready, paused or e-stopped, starts the loop
(reading the first frame once started when the vehicle had none: a MAVLink vehicle on
the ground), paces it in auto mode, steps it, reports holds (once per step and reason:
stored as a failsafe event and shown), and when the episode ends, the sortie is stopped
or the loop raises, closes the sortie in the store with the episode's final observation
(``StepLoop.final_obs``), once the loop's observers have heard the end (the loop tells
them at the episode's end; a stop or an error is told through ``StepLoop.end``). The
state itself is the state machine's (``server.sorties.run.SortieRun``), which the driver
reaches through ``FlightControl`` only.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from core.end_reasons import EndReason
from core.runner import Frame, Held, StepLoop
from server.sorties.publisher import SortiePublisher

log = logging.getLogger(__name__)

EventSink = Callable[[str, int | None, dict[str, Any]], None]  # kind, t, detail
EndSink = Callable[[EndReason | None, np.ndarray | None, str | None], None]  # reason, obs, note


class FlightControl(Protocol):
    """What the driver asks of the sortie's state machine, and what it tells it."""

    @property
    def stop_reason(self) -> str | None:
        """Why the sortie was stopped (or failed), if it was."""
        ...

    def wait_to_fly(self) -> bool:
        """Block while the sortie may not fly (ready, paused, e-stopped); False once it
        is being stopped."""
        ...

    def held(self, reason: str) -> bool:
        """The step could not be settled: the sortie holds; False when it is being
        stopped (a hold then is the stop's, nothing to report)."""
        ...

    def settled(self) -> None:
        """A step flew: a holding sortie runs again."""
        ...

    def failed(self, note: str) -> None:
        """The loop raised: the sortie ends, ``note`` its stop reason."""
        ...

    def ending(self, end_reason: EndReason | None) -> str | None:
        """No step will follow: the end reason kept; why the sortie ends (the episode's
        end reason, else the stop reason)."""
        ...

    def ended(self, why: str | None) -> None:
        """The store was told (or failed to be): the sortie has ended."""
        ...


class SortieDriver:
    """Flies ``loop`` on a thread of its own from ``start`` until the episode ends or
    ``control`` stops it. ``pace_hz``: steps per second at most (auto mode, where no
    overseer sets the pace); None flies as fast as the decisions come."""

    def __init__(
        self,
        *,
        sortie_id: int,
        loop: StepLoop,
        first_frame: Frame | None,
        pace_hz: float | None,
        control: FlightControl,
        publisher: SortiePublisher,
        record_event: EventSink,
        record_end: EndSink,
    ) -> None:
        self.sortie_id = sortie_id
        self.loop = loop
        self._first_frame = first_frame
        self._period_s = None if pace_hz is None else 1.0 / pace_hz
        self._control = control
        self._publisher = publisher
        self._record_event = record_event
        self._record_end = record_end
        self._last_hold: tuple[int, str] | None = None
        self._thread = threading.Thread(target=self._run, name=f"sortie-{sortie_id}", daemon=True)

    def start(self) -> None:
        """Start the thread (it waits until the sortie may fly)."""
        self._thread.start()

    def join(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the thread to end (after a stop)."""
        self._thread.join(timeout_s)

    def _run(self) -> None:
        end_reason: EndReason | None = None
        try:
            end_reason = self._fly()
        except Exception as exc:  # the loop must never die silently: end with the reason
            log.exception("sortie %s stopped on an error", self.sortie_id)
            self._control.failed(f"error: {type(exc).__name__}: {exc}")
        self._finish(end_reason)

    def _fly(self) -> EndReason | None:
        """Step until the episode ends (its end reason) or the sortie is stopped (None)."""
        # No first frame (a MAVLink vehicle on the ground): read it once started.
        started = self._first_frame is not None
        if started:
            self.loop.start(self._first_frame)
        next_at = time.monotonic()
        while self._control.wait_to_fly():
            if not started:
                self.loop.start()
                started = True
            if self._period_s is not None:
                delay = next_at - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                next_at = max(next_at + self._period_s, time.monotonic() - self._period_s)
            result = self.loop.step()
            if isinstance(result, Held):
                self._on_hold(result)
                continue
            self._last_hold = None
            self._control.settled()
            if self.loop.done:
                return result.execution.end_reason
        return None

    def _on_hold(self, held: Held) -> None:
        if not self._control.held(held.reason):
            return
        key = (held.t, held.reason)
        if key != self._last_hold:
            self._last_hold = key
            self._record_event("hold", held.t, {"reason": held.reason})
            self._publisher.held(held.t, held.reason)

    def _finish(self, end_reason: EndReason | None) -> None:
        # Observers first (frame files flushed, the map told), then the store closes it.
        # An episode that ended has told them itself; a stopped or failed one has not.
        if not self.loop.ended:
            try:
                self.loop.end(self._control.stop_reason)
            except Exception:  # an observer's failure must not keep the sortie open
                log.exception("sortie %s: observer failed at the end", self.sortie_id)
        final_obs = None
        if end_reason is not None:
            try:
                final_obs = self.loop.final_obs
            except Exception:  # the final observation is a nicety; the end is not
                log.exception("sortie %s: no final observation", self.sortie_id)
        why = self._control.ending(end_reason)
        try:
            self._record_end(end_reason, final_obs, self._control.stop_reason)
        finally:
            self._control.ended(why)
