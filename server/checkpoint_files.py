"""A registered checkpoint's file, checked before anything relies on it.

The registry holds a path and a sha256; the file can be missing, truncated or flipped on
disk. Promotion and rollback check it (``verify_checkpoint_file``: it loads, its seal
holds, it hashes to the registry's sha256) before they commit, so a corrupt file never
becomes active; ``/api/ready`` asks ``ActiveCheckpointProbe`` whether the active one still
loads; the worker loads parents and references the same way.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path

from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import CheckpointError, load_checkpoint
from storage.models import Checkpoint


class CheckpointFileError(Exception):
    """The file of a registered checkpoint cannot be used; the message says why."""


def resolve_path(stored: str, data_dir: Path) -> Path:
    """A registry path: absolute as is; relative ones inside the data directory if there,
    else relative to the working directory (how the shipped novice is registered)."""
    path = Path(stored)
    if path.is_absolute() or not (data_dir / path).exists():
        return path
    return data_dir / path


def verify_checkpoint_file(row: Checkpoint, data_dir: Path) -> LoadedCheckpoint:
    """Load the checkpoint's file; ``CheckpointFileError`` unless it loads and its sha256 is
    the registry's."""
    path = resolve_path(row.path, data_dir)
    try:
        loaded = load_checkpoint(path)
    except CheckpointError as exc:
        raise CheckpointFileError(f"checkpoint {row.id}: {exc}") from exc
    if loaded.meta.sha256 != row.sha256:
        raise CheckpointFileError(
            f"checkpoint {row.id}: file {path} hashes to {loaded.meta.sha256},"
            f" the registry holds {row.sha256}"
        )
    return loaded


@dataclass(frozen=True)
class _FileState:
    checkpoint_id: int
    sha256: str
    path: str
    mtime_ns: int
    size: int


class ActiveCheckpointProbe:
    """Whether a checkpoint's file loads, re-checked only when the row or the file changed
    (a readiness probe is polled; hashing the file at every poll would be waste)."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir
        self._lock = threading.Lock()
        self._last: tuple[_FileState, str | None] | None = None

    def problem(self, row: Checkpoint) -> str | None:
        """None when ``row``'s file is sound, else the reason it is not."""
        path = resolve_path(row.path, self.data_dir)
        try:
            st = os.stat(path)
        except OSError as exc:
            return f"checkpoint {row.id}: cannot read {path}: {exc.strerror}"
        state = _FileState(row.id, row.sha256, str(path), st.st_mtime_ns, st.st_size)
        with self._lock:
            if self._last is not None and self._last[0] == state:
                return self._last[1]
            try:
                verify_checkpoint_file(row, self.data_dir)
                problem = None
            except CheckpointFileError as exc:
                problem = str(exc)
            self._last = (state, problem)
            return problem
