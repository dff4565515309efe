"""Fan-out of a sortie's live messages to its WebSocket viewers, slow ones included.

The loop thread publishes; each viewer has its own small outbox drained by its own
sender task. JSON messages queue (bounded: a viewer that falls far behind is resynced
with the current state instead of queueing forever); frames never queue: each viewer
keeps only the newest frame of each kind, so a slow viewer gets the freshest frame and
neither the loop nor the other viewers ever wait for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

FRAME_RGB_JPEG = 1
FRAME_MASK_PNG = 2
MAX_QUEUED_MESSAGES = 256


def frame_message(kind: int, t: int, payload: bytes) -> bytes:
    """``[1 byte kind][4 bytes t, big-endian][payload]`` (server/API.md)."""
    return struct.pack(">BI", kind, t) + payload


class Viewer:
    """One connection's outbox: queued JSON texts and the latest frame per kind."""

    def __init__(self, resync: Callable[[], list[dict[str, Any]]]) -> None:
        self._texts: deque[str] = deque()
        self._frames: dict[int, bytes] = {}
        self._wake = asyncio.Event()
        self._resync = resync
        self.closed = False
        self.dropped_frames = 0

    def push_text(self, text: str) -> None:
        """Queue a JSON text (on the event loop's thread)."""
        if len(self._texts) >= MAX_QUEUED_MESSAGES:
            # Too far behind: drop the backlog and send the current state instead.
            self._texts.clear()
            self._texts.extend(json.dumps(m) for m in self._resync())
        self._texts.append(text)
        self._wake.set()

    def push_frame(self, kind: int, message: bytes) -> None:
        """Replace this viewer's pending frame of ``kind`` (on the event loop's thread)."""
        if kind in self._frames:
            self.dropped_frames += 1
        self._frames[kind] = message
        self._wake.set()

    async def next_batch(self) -> tuple[list[str], list[bytes]]:
        """Wait for something to send; texts first, then the newest frames."""
        while not self._texts and not self._frames:
            self._wake.clear()
            await self._wake.wait()
        texts = list(self._texts)
        self._texts.clear()
        frames = [self._frames[k] for k in sorted(self._frames)]
        self._frames.clear()
        return texts, frames


class SortieHub:
    """The viewers of one sortie; ``publish_*`` may be called from any thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._viewers: set[Viewer] = set()
        self._lock = threading.Lock()

    @property
    def n_viewers(self) -> int:
        """Connected viewers."""
        return len(self._viewers)

    def add(self, viewer: Viewer) -> None:
        """Register a viewer (event loop thread)."""
        with self._lock:
            self._viewers.add(viewer)

    def remove(self, viewer: Viewer) -> None:
        """Forget a viewer (event loop thread)."""
        viewer.closed = True
        with self._lock:
            self._viewers.discard(viewer)

    def publish_json(self, message: dict[str, Any]) -> None:
        """Send ``message`` to every viewer."""
        if not self._viewers:
            return
        text = json.dumps(message)

        def deliver() -> None:
            for viewer in self._snapshot():
                viewer.push_text(text)

        self._call(deliver)

    def publish_frame(self, kind: int, t: int, payload: bytes) -> None:
        """Offer a frame to every viewer (each keeps only its newest)."""
        if not self._viewers:
            return
        message = frame_message(kind, t, payload)

        def deliver() -> None:
            for viewer in self._snapshot():
                viewer.push_frame(kind, message)

        self._call(deliver)

    def _snapshot(self) -> list[Viewer]:
        with self._lock:
            return list(self._viewers)

    def _call(self, fn: Callable[[], object]) -> None:
        # A closed event loop means the server is stopping: nobody is left to tell.
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(fn)
