"""The 3-D map through the console's own origin: ``/map/`` (viser's page) and its
WebSocket, behind the console's session and roles.

viser binds a loopback port only this process talks to (``require_loopback``); the
console relays it, so a deployment exposes one port and one login. Why a relay rather
than a socket only the console reaches: viser's server listens on TCP only (it takes a
host and a port), and a relay is also the one place where the console's rules apply to
the map: the same cookie, the same roles, the same revocations.

- HTTP ``GET /map/{file}``: the session cookie or a bearer token, a role that watches
  live sorties (``MAP_ROLES``: overseer, admin, as the sortie WebSocket; an annotator
  gets a 403), then viser's file, gzip passed through as it came. ``Cache-Control:
  no-store`` (no shared cache keeps an authenticated page), and only the console's own
  pages may frame it (``frame-ancestors 'self'``).
- WebSocket ``/map`` (where viser's page at ``/map/`` connects): the Origin, the token,
  the role, as ``server.api.ws``; a refusal is accepted and closed at once with 4403 /
  4401 / 4404 so that a page can read why. Once open, the socket joins the console's
  ``ConnectionRegistry``: a logout or a revoked token closes it at once, an expired
  token or a demotion within ``token_recheck_s``.

An iframe cannot send an ``Authorization`` header: the session cookie (HttpOnly,
SameSite=Strict) already reaches ``/map/`` because the map is now same-origin, so the
console page hands the iframe nothing and no token ever appears in a URL.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import re
from datetime import datetime
from typing import Annotated

import httpx
import websockets.asyncio.client
from fastapi import APIRouter, Depends, HTTPException, Request, WebSocket, status
from fastapi.responses import JSONResponse, RedirectResponse, Response
from sqlalchemy.orm import Session
from websockets.exceptions import InvalidHandshake
from websockets.typing import Subprotocol

from server.api.ws import WS_ROLES, _origin_allowed
from server.connections import CLOSE_FORBIDDEN, CLOSE_UNAUTHENTICATED, LiveConnection
from server.deps import Principal, StateDep, authenticate_token, require_roles
from server.map.relay import MAX_MAP_MESSAGE_BYTES, close_reason, relay
from server.map.scene import MapError, MapServer
from server.security import SESSION_COOKIE, bearer_token
from server.state import AppState
from storage.errors import AuthError
from storage.users import token_expiry

log = logging.getLogger(__name__)

MAP_PATH = "/map/"
# Who may see where the drones are: whoever may watch a live sortie. The same roles as
# the sortie WebSocket, so a demotion closes both kinds of socket alike.
MAP_ROLES = WS_ROLES
CLOSE_NO_MAP = 4404
CLOSE_MAP_DOWN = 1011
UPSTREAM_TIMEOUT_S = 5.0
MAX_PATH_CHARS = 200
# Path segments of viser's files: no segment starts with a dot (no "..", no dotfile).
_FILE_PATH = re.compile(r"^(?:[A-Za-z0-9_-][A-Za-z0-9._-]*)(?:/[A-Za-z0-9_-][A-Za-z0-9._-]*)*$")
PASSED_HEADERS = ("content-type", "content-encoding")
MAP_HEADERS = {
    "Cache-Control": "no-store",
    # Only the console's pages may frame the map, and the map's page may connect to this
    # origin only: viser's client would follow a ?websocket= to any server's scene.
    "Content-Security-Policy": "frame-ancestors 'self'; connect-src 'self' data: blob:",
    "X-Frame-Options": "SAMEORIGIN",
    "X-Content-Type-Options": "nosniff",
}

router = APIRouter(include_in_schema=False)
MapWatcher = Annotated[Principal, Depends(require_roles(*MAP_ROLES))]


def require_loopback(host: str) -> None:
    """``MapError`` unless ``host`` is a loopback address: the map's own port must not
    be reachable from outside; browsers reach it through the console at ``/map/``."""
    if host == "localhost":
        return
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise MapError(
            f"the map binds to loopback only (got SPAR_MAP_HOST={host!r}): browsers reach it "
            f"through the console at {MAP_PATH}, behind its login"
        )


def _map_of(state: AppState) -> MapServer:
    if state.map_server is None or not state.map_server.running:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, "this console runs without its 3-D map (--no-map)"
        )
    return state.map_server


@router.get("/map")
async def map_root(_principal: MapWatcher) -> RedirectResponse:
    """``/map`` -> ``/map/``: viser's page connects its WebSocket relative to its URL."""
    return RedirectResponse(MAP_PATH, status.HTTP_307_TEMPORARY_REDIRECT)


@router.api_route("/map/{path:path}", methods=["GET", "HEAD"])
async def map_file(
    path: str, request: Request, _principal: MapWatcher, state: StateDep
) -> Response:
    """One of viser's files (``/map/`` is its page), fetched from the loopback port."""
    map_server = _map_of(state)
    _refuse_foreign_scene(request)
    if len(path) > MAX_PATH_CHARS or (path and not _FILE_PATH.match(path)):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no map file at {MAP_PATH}{path[:80]}")
    headers = {"Accept-Encoding": request.headers.get("accept-encoding", "identity")}
    try:
        async with httpx.AsyncClient(base_url=map_server.url, timeout=UPSTREAM_TIMEOUT_S) as http:
            upstream = await http.send(
                # GET for a HEAD too: viser's server (websockets) parses GET requests only.
                http.build_request("GET", "/" + path, headers=headers),
                stream=True,
            )
            body = b"".join([chunk async for chunk in upstream.aiter_raw()])
    except httpx.HTTPError as exc:
        log.warning("the 3-D map did not answer: %s", exc)
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE, "the 3-D map is not answering"
        ) from exc
    if upstream.status_code == status.HTTP_404_NOT_FOUND:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no map file at {MAP_PATH}{path}")
    if upstream.status_code != status.HTTP_200_OK:
        raise HTTPException(
            status.HTTP_502_BAD_GATEWAY, f"the 3-D map answered {upstream.status_code}"
        )
    passed = {k: upstream.headers[k] for k in PASSED_HEADERS if k in upstream.headers}
    return Response(body, headers=passed | MAP_HEADERS)


def _refuse_foreign_scene(request: Request) -> None:
    """A 400 for a link that would make viser's page show another server's scene (or a
    recorded file) under the console's name: ``?websocket=`` other than this ``/map``,
    ``?playbackPath=``. viser's page writes its own ``?websocket=`` into its URL, so a
    reload sends that one, which passes."""
    host = request.headers.get("host", "")
    own = {f"{scheme}://{host}/map" for scheme in ("ws", "wss")}
    servers = request.query_params.getlist("websocket")
    if any(s not in own for s in servers) or "playbackPath" in request.query_params:
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST,
            "the map shows this console's scene only: no ?websocket= to another server, "
            "no ?playbackPath=",
        )


@router.api_route("/map/{path:path}", methods=["POST", "PUT", "PATCH", "DELETE"])
async def map_read_only(path: str) -> JSONResponse:
    """The map is read-only: every other method is a 405 naming the ones it has."""
    return JSONResponse(
        {"detail": "the 3-D map is read-only: GET or HEAD"},
        status.HTTP_405_METHOD_NOT_ALLOWED,
        headers={"Allow": "GET, HEAD"},
    )


@router.websocket("/map")
@router.websocket("/map/")
async def map_socket(ws: WebSocket) -> None:
    """viser's WebSocket, relayed to the loopback map for a logged-in map watcher."""
    state: AppState = ws.app.state.spar
    offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")][:4]
    if not _origin_allowed(ws, state):
        await _refuse(ws, offered, CLOSE_FORBIDDEN, "cross-origin WebSocket refused")
        return
    token = bearer_token(ws.headers.get("authorization")) or ws.cookies.get(SESSION_COOKIE)
    try:
        principal, expires_at = await asyncio.to_thread(_principal, state, token)
    except PermissionError as exc:
        await _refuse(ws, offered, CLOSE_UNAUTHENTICATED, str(exc))
        return
    if principal.role not in MAP_ROLES:
        await _refuse(ws, offered, CLOSE_FORBIDDEN, f"role {principal.role} cannot see the map")
        return
    if state.map_server is None or not state.map_server.running:
        await _refuse(ws, offered, CLOSE_NO_MAP, "this console runs without its 3-D map")
        return
    try:
        upstream = await websockets.asyncio.client.connect(
            state.map_server.url.replace("http://", "ws://", 1),
            subprotocols=[Subprotocol(p) for p in offered] or None,
            max_size=MAX_MAP_MESSAGE_BYTES,
            compression=None,  # as viser's own server: its frames are compressed already
            open_timeout=UPSTREAM_TIMEOUT_S,
        )
    except (OSError, InvalidHandshake, TimeoutError) as exc:
        log.warning("the 3-D map refused the relay: %s", exc)
        await _refuse(ws, offered, CLOSE_MAP_DOWN, "the 3-D map is not answering")
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    conn = LiveConnection(
        ws, principal.token, principal.token_sha, principal.user_id, principal.role, expires_at
    )
    state.connections.add(conn)
    try:
        await relay(ws, upstream, conn.refusal)
    finally:
        state.connections.remove(conn)
        with contextlib.suppress(Exception):
            await upstream.close()


def _principal(state: AppState, token: str | None) -> tuple[Principal, datetime]:
    """The socket's principal and its token's expiry (``PermissionError`` if refused)."""
    with state.store.sessions() as session:
        return _authenticated(session, token)


def _authenticated(session: Session, token: str | None) -> tuple[Principal, datetime]:
    try:
        principal = authenticate_token(session, token, via_cookie=False)
        return principal, token_expiry(session, principal.token)
    except HTTPException as exc:
        raise PermissionError(str(exc.detail)) from exc
    except AuthError as exc:
        raise PermissionError(str(exc)) from exc


async def _refuse(ws: WebSocket, offered: list[str], code: int, reason: str) -> None:
    """Accept, then close with ``code``. The offered viser subprotocol is selected: a
    browser fails a handshake that drops the one it asked for, and its page would then
    see only 1006 instead of the reason."""
    await ws.accept(subprotocol=offered[0] if offered else None)
    await ws.close(code=code, reason=close_reason(reason))
