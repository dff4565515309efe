"""A raw WebSocket viewer of the map: what a browser tab would receive, decoded."""

from __future__ import annotations

import time
from typing import Any

import msgspec
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect


class MapViewer:
    """Connects as viser's web client does and decodes the windows of messages it gets.

    Wire format (viser.infra._message_producer): 8 bytes inner size, 8 bytes compressed
    size, zstd-compressed msgpack ``{"messages": [...]}``, then raw binary buffers.
    """

    def __init__(self, url: str) -> None:
        self._ws: ClientConnection = connect(
            url.replace("http://", "ws://"),
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
        )
        self.messages: list[dict[str, Any]] = []

    def drain(self, quiet_s: float = 0.3, limit_s: float = 5.0) -> list[dict[str, Any]]:
        """Receive until nothing arrives for ``quiet_s``; returns the new messages."""
        new: list[dict[str, Any]] = []
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            try:
                data = self._ws.recv(timeout=quiet_s)
            except TimeoutError:
                break
            assert isinstance(data, bytes)
            size = int.from_bytes(data[:8], "little")
            packed = int.from_bytes(data[8:16], "little")
            inner = zstandard.ZstdDecompressor().decompress(
                data[16 : 16 + packed], max_output_size=size
            )
            new += msgspec.msgpack.decode(inner)["messages"]
        self.messages += new
        return new

    def close(self) -> None:
        self._ws.close()


def created_nodes(messages: list[dict[str, Any]]) -> set[str]:
    """Names of the scene nodes the messages create (``...Message`` with props)."""
    return {m["name"] for m in messages if "props" in m and "name" in m}
