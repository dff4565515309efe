"""A WebSocket relay between a browser's socket (Starlette) and viser's (loopback).

Frames pass as they came, binary as binary: viser's wire format (zstd msgpack with raw
numpy buffers behind it) is never decoded here, so nothing in it can be altered. What
the relay does refuse, each with a close code and a reason the viewer can read:

- a viewer frame over ``max_viewer_bytes`` (1009): viser's client sends camera poses
  and GUI values, a few hundred bytes; a bigger frame is not a map viewer's;
- a text frame from the viewer (1003): viser speaks binary only;
- a frame from the map over the upstream's ``max_size`` (1009, websockets' own limit);
- any frame once ``refusal()`` says the viewer's session is over (a logout, an expiry,
  a revocation: ``server.connections``), in either direction.

The relay ends when either side ends; the other side is then closed too.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass

from starlette.websockets import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import ClientConnection
from websockets.exceptions import ConnectionClosed

log = logging.getLogger(__name__)

CLOSE_NORMAL = 1000
CLOSE_GOING_AWAY = 1001
CLOSE_UNSUPPORTED = 1003
CLOSE_TOO_BIG = 1009
CLOSE_INTERNAL = 1011
# Codes a close frame may not carry (RFC 6455 7.4.1): they only describe a missing one.
UNSENDABLE_CODES = frozenset({1005, 1006, 1015})
MAX_CLOSE_REASON_BYTES = 123
MAX_VIEWER_MESSAGE_BYTES = 256 * 1024
# viser's own server accepts 50 MB per message; the river meshes are a few MB at most.
MAX_MAP_MESSAGE_BYTES = 64 * 2**20

Refusal = Callable[[], tuple[int, str] | None]


@dataclass(frozen=True)
class RelayEnd:
    """How a relay ended: who ended it, and the close sent to the viewer (None when the
    viewer had already gone)."""

    by: str  # "viewer", "map" or "session"
    viewer_close: tuple[int, str] | None


def close_reason(text: str) -> str:
    """``text`` cut to what a close frame holds after its code."""
    return text.encode()[:MAX_CLOSE_REASON_BYTES].decode(errors="ignore")


async def relay(
    viewer: WebSocket,
    upstream: ClientConnection,
    refusal: Refusal,
    *,
    max_viewer_bytes: int = MAX_VIEWER_MESSAGE_BYTES,
) -> RelayEnd:
    """Pass frames both ways until one side ends; close the other; say how it ended."""
    down = asyncio.create_task(_map_to_viewer(viewer, upstream, refusal))
    up = asyncio.create_task(_viewer_to_map(viewer, upstream, refusal, max_viewer_bytes))
    try:
        done, _ = await asyncio.wait({down, up}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (down, up):
            task.cancel()
        await asyncio.gather(down, up, return_exceptions=True)
    end = next(iter(done)).result()
    with contextlib.suppress(Exception):
        await upstream.close(CLOSE_NORMAL if end.by == "viewer" else CLOSE_GOING_AWAY)
    if end.viewer_close is not None:
        code, reason = end.viewer_close
        with contextlib.suppress(Exception):  # the viewer may be gone meanwhile
            await viewer.close(code=code, reason=close_reason(reason))
    return end


async def _viewer_to_map(
    viewer: WebSocket, upstream: ClientConnection, refusal: Refusal, max_bytes: int
) -> RelayEnd:
    while True:
        try:
            message = await viewer.receive()
        except (WebSocketDisconnect, RuntimeError):  # closed under us (a revocation)
            return RelayEnd("viewer", None)
        if message["type"] == "websocket.disconnect":
            return RelayEnd("viewer", None)
        refused = refusal()
        if refused is not None:
            return RelayEnd("session", refused)
        data = message.get("bytes")
        if data is None:
            return RelayEnd(
                "viewer", (CLOSE_UNSUPPORTED, "the map takes binary viser messages only")
            )
        if len(data) > max_bytes:
            return RelayEnd("viewer", (CLOSE_TOO_BIG, f"map viewer message over {max_bytes} bytes"))
        try:
            await upstream.send(data)
        except ConnectionClosed:
            return RelayEnd("map", _map_close(upstream))


async def _map_to_viewer(
    viewer: WebSocket, upstream: ClientConnection, refusal: Refusal
) -> RelayEnd:
    try:
        async for data in upstream:
            refused = refusal()
            if refused is not None:
                return RelayEnd("session", refused)
            if isinstance(data, bytes):
                await viewer.send_bytes(data)
            else:
                await viewer.send_text(data)
    except ConnectionClosed as exc:
        if exc.sent is not None and exc.sent.code == CLOSE_TOO_BIG:
            return RelayEnd("map", (CLOSE_TOO_BIG, "the map sent a message over the relay's limit"))
        return RelayEnd("map", _map_close(upstream))
    except (WebSocketDisconnect, RuntimeError):  # the viewer went, or was closed under us
        return RelayEnd("viewer", None)
    return RelayEnd("map", _map_close(upstream))


def _map_close(upstream: ClientConnection) -> tuple[int, str]:
    """The close to pass on to the viewer when the map's side ended: viser's own (1002 on
    a version mismatch, which its client does not retry), else "the map stopped"."""
    code = upstream.close_code
    if code is None or code in UNSENDABLE_CODES:
        return CLOSE_INTERNAL, "the map's connection dropped"
    reason = upstream.close_reason or "the map closed the connection"
    return code, reason
