"""A registered checkpoint, loaded from the store and checked before anything relies on it.

The registry holds the bytes (``storage.checkpoint_blobs``: in the database since
migration 0008) and a sha256; the bytes can be corrupted or, for a pre-0008 row, its file
missing. Every load goes through ``load_registered``: the bytes must hash to the
registry's sha256 and the checkpoint must load (seal, architecture, weights). Promotion
and rollback call it before they commit, so a corrupt checkpoint never becomes active;
``/api/ready`` asks ``ActiveCheckpointProbe`` whether the active one still loads; the
worker loads parents, references and its candidates the same way, and so do the sorties
and the hot-swap watcher.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.orm import Session

from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import CheckpointError, load_checkpoint
from storage.checkpoint_blobs import CorruptCheckpointError, read_checkpoint_bytes, stored_size
from storage.models import Checkpoint

# How long the probe trusts its last verdict on an unchanged row (id, sha256, size): a
# blob corrupted in place keeps its size, and re-reading it at every poll would be waste.
PROBE_RECHECK_S = 60.0


class CheckpointFileError(Exception):
    """A registered checkpoint cannot be used; the message says why."""


def registered_bytes(session: Session, row: Checkpoint, data_dir: Path | None = None) -> bytes:
    """The checkpoint's bytes, checked against the registry's sha256 (``CheckpointFileError``)."""
    try:
        return read_checkpoint_bytes(session, row, data_dir=data_dir)
    except CorruptCheckpointError as exc:
        raise CheckpointFileError(str(exc)) from exc


def load_registered(
    session: Session, row: Checkpoint, data_dir: Path | None = None
) -> LoadedCheckpoint:
    """Load a registered checkpoint; ``CheckpointFileError`` unless its bytes hash to the
    registry's sha256 and it loads. ``data_dir``: where a pre-0008 row's file may be."""
    data = registered_bytes(session, row, data_dir)
    try:
        loaded = load_checkpoint(data)
    except CheckpointError as exc:
        raise CheckpointFileError(f"checkpoint {row.id}: {exc}") from exc
    if loaded.meta.sha256 != row.sha256:  # checked on the bytes already; the parse agrees
        raise CheckpointFileError(
            f"checkpoint {row.id}: loads as {loaded.meta.sha256}, the registry holds {row.sha256}"
        )
    return loaded


@dataclass(frozen=True)
class _RowState:
    checkpoint_id: int
    sha256: str
    size: int | None


class ActiveCheckpointProbe:
    """Whether a checkpoint loads, re-checked when its row or its size changed, or after
    ``recheck_s`` (a readiness probe is polled; loading at every poll would be waste)."""

    def __init__(self, data_dir: Path | None = None, *, recheck_s: float = PROBE_RECHECK_S):
        self.data_dir = data_dir
        self.recheck_s = recheck_s
        self._lock = threading.Lock()
        self._last: tuple[_RowState, float, str | None] | None = None

    def problem(self, session: Session, row: Checkpoint) -> str | None:
        """None when ``row``'s checkpoint is sound, else the reason it is not."""
        state = _RowState(row.id, row.sha256, stored_size(session, row.id))
        with self._lock:
            now = time.monotonic()
            if self._last is not None:
                last_state, checked_at, verdict = self._last
                if last_state == state and now - checked_at < self.recheck_s:
                    return verdict
            try:
                load_registered(session, row, self.data_dir)
                problem = None
            except CheckpointFileError as exc:
                problem = str(exc)
            # A legacy row adopted just now has a size from here on: key it as it is now.
            self._last = (_RowState(row.id, row.sha256, stored_size(session, row.id)), now, problem)
            return problem
