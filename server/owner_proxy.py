"""Requests for a sortie that another server flies are passed to that server (its owner).

Several ``spar serve`` processes share one store; a live sortie exists in the memory of
the one that flies it (``storage.server_leases``). Any server lists every sortie, and a
browser may open any of them through the server it is logged in on: that server relays
the sortie's live routes and its WebSocket to the owner, over the owner's internal URL
(``SPAR_SERVER_URL``). Relayed, not redirected: the browser keeps one origin, one
session cookie and one TLS endpoint (a deployment exposes one address; the servers'
own addresses stay internal), at the cost of one hop inside the cluster per message.

Only the live routes are relayed: a sortie's stored steps and summary are in the store,
which every server reads itself. The owner authenticates the relayed request again
(tokens are in the shared store), so relaying grants nothing; a relayed request is
marked and never relayed a second time (no loops while ownership changes hands).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
from typing import Any

import httpx
import websockets
from fastapi import WebSocket
from sqlalchemy.exc import SQLAlchemyError
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send
from websockets.exceptions import ConnectionClosed

from storage.server_leases import SortieOwner, sortie_owner

log = logging.getLogger(__name__)

FORWARDED_HEADER = "x-spar-relayed-by"
SERVED_BY_HEADER = "x-spar-served-by"
RELAY_TIMEOUT_S = 15.0
# The live routes of one sortie; /steps (stored) is answered by any server from the store.
_LIVE_PATH = re.compile(
    r"^/api/sorties/(?P<id>\d{1,18})"
    r"(?:/(?:start|pause|resume|estop|stop|vehicle|takeoff|land|decisions|online"
    r"|control/(?:take|release|handover)))?/?$"
)
# Headers that describe one hop, not the request (RFC 9110 7.6.1), and the ones httpx sets.
_HOP_HEADERS = frozenset(
    {
        "connection",
        "keep-alive",
        "proxy-authenticate",
        "proxy-authorization",
        "te",
        "trailer",
        "transfer-encoding",
        "upgrade",
        "host",
        "content-length",
    }
)


def remote_owner(state: Any, sortie_id: int) -> SortieOwner | None:
    """The other, alive server that flies ``sortie_id``; None when it is this server's, has
    ended, or its owner is gone (then the request is answered here, from the store)."""
    if state.manager.get(sortie_id) is not None:
        return None
    try:
        with state.store.sessions() as session:
            owner = sortie_owner(session, sortie_id)
    except SQLAlchemyError as exc:
        log.warning("owner of sortie %s unknown: %s", sortie_id, exc)
        return None
    if owner is None or not owner.alive or owner.server_id == state.manager.server_id:
        return None
    return owner


class OwnerProxy:
    """ASGI middleware: relays HTTP requests for another server's live sortie to it."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._client: httpx.AsyncClient | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        match = _LIVE_PATH.match(str(scope.get("path", "")))
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        state = getattr(scope["app"].state, "spar", None)
        if match is None or state is None or FORWARDED_HEADER in headers:
            await self.app(scope, receive, send)
            return
        owner = await asyncio.to_thread(remote_owner, state, int(match["id"]))
        if owner is None:
            await self.app(scope, receive, send)
            return
        await self._relay(scope, receive, send, headers, owner, state.manager.server_id)

    async def _relay(
        self,
        scope: Scope,
        receive: Receive,
        send: Send,
        headers: dict[str, str],
        owner: SortieOwner,
        me: str | None,
    ) -> None:
        body = b""
        while True:  # bounded by BodyLimit, outside this middleware
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body"):
                break
        if self._client is None:
            self._client = httpx.AsyncClient(timeout=RELAY_TIMEOUT_S)
        query = scope.get("query_string", b"").decode("latin-1")
        url = owner.url + str(scope["path"]) + (f"?{query}" if query else "")
        out = {k: v for k, v in headers.items() if k not in _HOP_HEADERS}
        out[FORWARDED_HEADER] = me or "unknown"
        try:
            answer = await self._client.request(scope["method"], url, headers=out, content=body)
        except httpx.HTTPError as exc:
            response = JSONResponse(
                {
                    "detail": f"this sortie is flown by server {owner.server_id}, which did not"
                    f" answer: {type(exc).__name__}"
                },
                status_code=502,
            )
            await response(scope, receive, send)
            return
        reply = [
            (k.encode("latin-1"), v.encode("latin-1"))
            for k, v in answer.headers.items()
            if k.lower() not in _HOP_HEADERS and k.lower() != "content-encoding"
        ]
        reply.append((SERVED_BY_HEADER.encode(), owner.server_id.encode("latin-1")))
        reply.append((b"content-length", str(len(answer.content)).encode()))
        await send({"type": "http.response.start", "status": answer.status_code, "headers": reply})
        await send({"type": "http.response.body", "body": answer.content})


async def relay_socket(ws: WebSocket, owner: SortieOwner, path: str, token: str) -> None:
    """Relay an accepted-to-be browser WebSocket to the owner's, both ways, until either
    side closes; the owner's close code and reason reach the browser unchanged."""
    url = "ws" + owner.url.removeprefix("http") + path
    try:
        upstream = await websockets.connect(
            url,
            additional_headers={"Authorization": f"Bearer {token}", FORWARDED_HEADER: "relay"},
            max_size=None,  # the owner bounds what it sends; frames are JPEGs of a few KB
            open_timeout=RELAY_TIMEOUT_S,
        )
    except (OSError, websockets.InvalidHandshake, TimeoutError) as exc:
        await ws.accept()
        await ws.close(code=1011, reason=f"owner server did not answer: {type(exc).__name__}")
        return
    await ws.accept()

    async def down() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_text(message)

    async def up() -> None:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        code, reason = upstream.close_code or 1000, upstream.close_reason or ""
        await upstream.close()
        with contextlib.suppress(RuntimeError, ConnectionClosed):  # the browser already went
            await ws.close(code=code if code != 1006 else 1011, reason=reason)
