"""Hot-swap: a promoted checkpoint reaches every running sortie between two of its steps.

``CheckpointSwapper.deliver`` loads the checkpoint off the loop threads (``load_checkpoint``
verifies the seal and the architecture), checks it is the one the registry names
(sha256), and offers a copy to each live ``PolicySlot``; each loop swaps it in
before its next proposal, keeping the GRU state. A corrupt or mismatched file is
refused and the slots keep the weights they fly.

``ActiveCheckpointWatcher`` is how promotions reach the server, wherever they happen
(a REST promote, a rollback, a worker's online auto-promotion, another server on the
same store): it polls the registry's active checkpoint and delivers each change, its
bytes read from the store (``server.checkpoint_files``: no shared disk).
"""

from __future__ import annotations

import copy
import logging
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from core.actions import NOOP
from core.model import RiverNet
from core.model.checkpoint import CheckpointError, CheckpointSource, load_checkpoint
from core.runner import PolicySlot, SwapRefusedError
from server.checkpoint_files import CheckpointFileError, registered_bytes
from storage.checkpoints import active_checkpoint

log = logging.getLogger(__name__)

SlotsProvider = Callable[[], Iterable[PolicySlot]]
# How often the server looks at the registry's active checkpoint: a worker's online
# auto-promotion waits for the next look before the sorties start loading the weights.
WATCH_INTERVAL_S = 0.05


@dataclass
class SwapResult:
    """What one delivery did: slots offered the weights, refused, or the whole file refused."""

    checkpoint_id: int
    offered: int = 0
    unchanged: int = 0  # slots already flying this checkpoint
    refused: list[str] = field(default_factory=list)  # per-slot refusals (architecture)
    error: str | None = None  # the file itself was refused: nothing was offered

    @property
    def ok(self) -> bool:
        """The weights were loaded and no slot refused them."""
        return self.error is None and not self.refused


class CheckpointSwapper:
    """Loads checkpoints and offers them to the slots ``slots()`` returns at that moment."""

    def __init__(self, slots: SlotsProvider) -> None:
        self._slots = slots
        self._lock = threading.Lock()  # one delivery at a time, in the order asked
        self.history: list[SwapResult] = []

    def deliver(self, *, checkpoint_id: int, path: CheckpointSource, sha256: str) -> SwapResult:
        """Load, verify and offer (blocking: call it from a background thread)."""
        with self._lock:
            result = SwapResult(checkpoint_id)
            try:
                net, meta = load_checkpoint(path)
            except CheckpointError as exc:
                result.error = str(exc)
            else:
                if meta.sha256 != sha256:
                    result.error = (
                        f"checkpoint {checkpoint_id}: {_named(path)} hashes to {meta.sha256},"
                        f" the registry holds {sha256}"
                    )
                else:
                    self._offer(net.eval(), result)
            if result.error is not None:
                log.error("hot-swap refused, sorties keep their weights: %s", result.error)
            self.history.append(result)
            return result

    def deliver_in_background(
        self, *, checkpoint_id: int, path: CheckpointSource, sha256: str
    ) -> threading.Thread:
        """``deliver`` on a thread of its own; returns the started thread."""
        thread = threading.Thread(
            target=self.deliver,
            kwargs={"checkpoint_id": checkpoint_id, "path": path, "sha256": sha256},
            name=f"swap-{checkpoint_id}",
            daemon=True,
        )
        thread.start()
        return thread

    def _offer(self, net: RiverNet, result: SwapResult) -> None:
        for slot in list(self._slots()):
            if slot.checkpoint_id == result.checkpoint_id and not slot.has_pending:
                result.unchanged += 1
                continue
            # A copy per sortie: each loop owns the net it flies. One forward here builds
            # the copy's numpy snapshot, so the loop's first step on it pays nothing extra.
            own = copy.deepcopy(net)
            own.act(np.zeros(own.cfg.obs_dim, dtype=np.float32), NOOP, greedy=True)
            try:
                slot.offer(own, result.checkpoint_id)
            except SwapRefusedError as exc:
                result.refused.append(str(exc))
                continue
            result.offered += 1


def _named(source: CheckpointSource) -> str:
    return f"its bytes ({len(source)} B)" if isinstance(source, bytes) else str(source)


class ActiveCheckpointWatcher:
    """Polls the active checkpoint every ``interval_s`` and delivers each change."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        swapper: CheckpointSwapper,
        *,
        interval_s: float = WATCH_INTERVAL_S,
    ) -> None:
        self._sessions, self.swapper, self.interval_s = sessions, swapper, interval_s
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="checkpoint-watcher", daemon=True)
        self._seen: int | None = None

    def start(self) -> None:
        """Note the active checkpoint (sorties already fly it), then watch for changes."""
        active = self._active()
        self._seen = active[0] if active is not None else None
        self._thread.start()

    def poke(self) -> None:
        """Look now (a promote route calls this so its own change goes out at once)."""
        self._wake.set()

    def stop(self) -> None:
        """End the thread (the server's shutdown)."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=10)

    def _active(self) -> tuple[int, str] | None:
        with self._sessions() as session:
            row = active_checkpoint(session)
            return (row.id, row.sha256) if row is not None else None

    def _bytes(self, checkpoint_id: int) -> bytes | None:
        """The active checkpoint's bytes from the store, read once per change (None: it is
        no longer the active one; the next look delivers its successor)."""
        with self._sessions() as session:
            row = active_checkpoint(session)
            if row is None or row.id != checkpoint_id:
                return None
            return registered_bytes(session, row)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.interval_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                active = self._active()
            except SQLAlchemyError as exc:  # the store away for a moment: look again later
                log.warning("cannot read the active checkpoint: %s", exc)
                continue
            if active is None or active[0] == self._seen:
                continue
            self._seen = active[0]
            checkpoint_id, sha256 = active
            try:
                data = self._bytes(checkpoint_id)
            except SQLAlchemyError as exc:  # the store away: the next look retries
                self._seen = None
                log.warning("cannot read checkpoint %s: %s", checkpoint_id, exc)
                continue
            except CheckpointFileError as exc:  # corrupt: refused, the sorties keep theirs
                result = SwapResult(checkpoint_id, error=str(exc))
                log.error("hot-swap refused, sorties keep their weights: %s", result.error)
                self.swapper.history.append(result)
                continue
            if data is None:
                self._seen = None
                continue
            self.swapper.deliver(checkpoint_id=checkpoint_id, path=data, sha256=sha256)


class LiveSorties(Protocol):
    """What the hot-swap needs of the server's sortie registry (``SortieManager``)."""

    def live_runs(self) -> Sequence[Any]:
        """Runs in flight; each has ``.loop.policy``, its ``PolicySlot``."""
        ...


def start_hot_swap(
    sessions: sessionmaker[Session],
    sorties: LiveSorties,
    *,
    interval_s: float = WATCH_INTERVAL_S,
) -> ActiveCheckpointWatcher:
    """A started watcher delivering every new active checkpoint to the live sorties."""
    swapper = CheckpointSwapper(lambda: [run.loop.policy for run in sorties.live_runs()])
    watcher = ActiveCheckpointWatcher(sessions, swapper, interval_s=interval_s)
    watcher.start()
    return watcher
