"""A raw WebSocket viewer of the map: what a browser tab would receive, decoded."""

from __future__ import annotations

import time
from collections.abc import Callable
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

    def __init__(self, url: str, headers: dict[str, str] | None = None) -> None:
        """``headers``: sent with the handshake (the console's session cookie, an Origin)."""
        self._ws: ClientConnection = connect(
            url.replace("http://", "ws://"),
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
            additional_headers=headers,
        )
        self.messages: list[dict[str, Any]] = []

    def until(
        self, done: Callable[[list[dict[str, Any]]], bool], limit_s: float = 10.0
    ) -> list[dict[str, Any]]:
        """Receive until ``done(new messages)`` holds (``AssertionError`` after ``limit_s``)."""
        new: list[dict[str, Any]] = []
        deadline = time.monotonic() + limit_s
        while not done(new):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"the viewer did not get what it waited for in {limit_s} s")
            try:
                data = self._ws.recv(timeout=left)
            except TimeoutError:
                continue
            assert isinstance(data, bytes)
            size = int.from_bytes(data[:8], "little")
            packed = int.from_bytes(data[8:16], "little")
            inner = zstandard.ZstdDecompressor().decompress(
                data[16 : 16 + packed], max_output_size=size
            )
            messages = msgspec.msgpack.decode(inner)["messages"]
            new += messages
            self.messages += messages
        return new

    def send(self, message: dict[str, Any]) -> None:
        """One message to viser, as its client encodes one (msgpack, binary)."""
        self._ws.send(msgspec.msgpack.encode(message))

    @property
    def socket(self) -> ClientConnection:
        return self._ws

    def close(self) -> None:
        self._ws.close()


def replay_done(messages: list[dict[str, Any]]) -> bool:
    """The initial replay of the scene to a new viewer is over."""
    return any(m["type"] == "ReplayDoneMessage" for m in messages)


def created_nodes(messages: list[dict[str, Any]]) -> set[str]:
    """Names of the scene nodes the messages create (``...Message`` with props)."""
    return {m["name"] for m in messages if "props" in m and "name" in m}
