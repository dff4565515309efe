"""A viser viewer for the map benchmarks: a WebSocket client in its own thread.

``MapViewer`` connects with viser's subprotocol and hands every message it receives to
``on_message``; the benchmarks subclass it to count bytes or note arrival times. Used as
a context manager: entering waits (10 s at most) until the viewer is connected.
"""

from __future__ import annotations

import asyncio
import threading
from typing import Self

import viser
import websockets.asyncio.client
from websockets.typing import Subprotocol


class MapViewer:
    """A viser viewer of ``url`` (http:// or ws://) in its own thread."""

    def __init__(self, url: str, headers: dict[str, str] | None = None) -> None:
        self.url = url.replace("http://", "ws://")
        self.headers = headers
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    def __enter__(self) -> Self:
        self._thread.start()
        if not self._ready.wait(timeout=10):
            raise RuntimeError(f"viewer could not connect to {self.url}")
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def on_message(self, data: str | bytes) -> None:
        """One message from the map (the viewer's thread calls it)."""

    async def _run(self) -> None:
        async with websockets.asyncio.client.connect(
            self.url,
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            max_size=None,
            additional_headers=self.headers,
        ) as ws:
            self._ready.set()
            while not self._stop.is_set():
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=0.1)
                except TimeoutError:
                    continue  # look at the stop flag ten times a second
                self.on_message(data)
