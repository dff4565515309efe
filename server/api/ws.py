"""The per-sortie WebSocket: proposals, frames and state out; decisions in.

Checks, in order: the Origin (a cross-site page may not drive a vehicle with the
visitor's cookie), the token (cookie, ``?token=`` or ``Authorization``), the role, the
sortie. A refusal accepts the socket and closes it at once with its code (4403, 4401,
4404): refused during the handshake, a browser would see only a failed connection with
code 1006, and could not tell "stop retrying" from "the network dropped". Each incoming
message is checked against the socket's token in memory
(``server.connections``: revoking, disabling or demoting closes the socket at once in
this process, within ``token_recheck_s`` from anywhere else), then handled on the event
loop: a decision reaches the step loop's gate without a thread hop or a database read.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from datetime import datetime
from typing import Any
from urllib.parse import SplitResult, urlsplit

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from core.runner import DecisionConflictError
from core.runner.gate import NotAQueryError
from server import connections
from server.api import strict_json
from server.api.presenters import sortie_public
from server.api.query_schemas import AnswerIn
from server.api.schemas import DecisionIn
from server.connections import CLOSE_FORBIDDEN, CLOSE_UNAUTHENTICATED, LiveConnection
from server.deps import Principal, authenticate_token
from server.owner_proxy import relay_socket, remote_owner
from server.security import SESSION_COOKIE, bearer_token
from server.sorties.answers import answer_query
from server.sorties.hub import Viewer
from server.sorties.run import NotInControlError, SortieRun, SortieStateError
from server.state import AppState
from storage.errors import AuthError
from storage.models import Role
from storage.sortie_queries import summaries
from storage.users import require_live_token, token_expiry

log = logging.getLogger(__name__)
router = APIRouter()

MAX_MESSAGE_BYTES = 4096
CLOSE_UNKNOWN_SORTIE = 4404
CLOSE_TOO_BIG = 1009
CLOSE_NOT_JSON = 1003
WS_ROLES = (Role.OVERSEER, Role.ADMIN)
# Messages whose handling writes to the store (an e-stop is audited): off the event loop.
STORE_MESSAGES = frozenset({"estop"})


def close_connections(
    state: AppState, token_shas: list[str], reason: str, code: int = CLOSE_UNAUTHENTICATED
) -> None:
    """Refuse and close every WebSocket opened with one of these tokens (just revoked)."""
    connections.close_connections(state.connections, state.event_loop, token_shas, reason, code)


async def recheck_open_tokens(state: AppState) -> None:
    """Until cancelled: every ``token_recheck_s``, close the sockets whose token the store
    now refuses (a revocation from the CLI or another process, an expiry) or whose user
    may no longer watch."""
    while True:
        await asyncio.sleep(state.settings.token_recheck_s)
        if len(state.connections):
            try:
                await asyncio.to_thread(_recheck, state)
            except Exception:  # a store hiccup: the next round tries again
                log.exception("re-checking the open WebSockets' tokens failed")


def _recheck(state: AppState) -> None:
    def role_of(token: str) -> Role:
        with state.store.sessions() as session:
            return require_live_token(session, token)

    connections.recheck_tokens(state.connections, state.event_loop, role_of, WS_ROLES)


DEFAULT_PORTS = {"http": 80, "https": 443}


def _origin_allowed(ws: WebSocket, state: AppState) -> bool:
    """The page's origin is the console's own (http or https on the Host the socket was
    opened to) or one of ``SPAR_ALLOWED_ORIGINS``: scheme, host and port all compared."""
    origin = ws.headers.get("origin")
    if origin is None:
        return True  # not a browser (browsers always send Origin on WebSockets)
    host = ws.headers.get("host", "")
    own = [f"{scheme}://{host}" for scheme in DEFAULT_PORTS]
    allowed = {_origin_key(o) for o in (*own, *state.settings.allowed_origins)}
    key = _origin_key(origin)
    return key is not None and key in allowed


def _origin_key(origin: str) -> tuple[str, str, int] | None:
    """(scheme, host, port) of an http(s) origin, default ports filled in; None for any
    other scheme (``ftp://``, ``null``, a file) or a malformed one."""
    try:
        parts: SplitResult = urlsplit(origin.strip())
        port = parts.port
    except ValueError:
        return None
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS or not parts.hostname:
        return None
    return scheme, parts.hostname.lower(), port if port is not None else DEFAULT_PORTS[scheme]


def _token(ws: WebSocket) -> str | None:
    return (
        bearer_token(ws.headers.get("authorization"))
        or ws.query_params.get("token")
        or ws.cookies.get(SESSION_COOKIE)
    )


MAX_CLOSE_REASON_BYTES = 123  # what a close frame holds after its code (RFC 6455)


def _close_reason(text: str) -> str:
    return text.encode()[:MAX_CLOSE_REASON_BYTES].decode(errors="ignore")


async def _refuse(ws: WebSocket, code: int, reason: str) -> None:
    """Accept, then close with ``code``: the one refusal a browser's page can read."""
    await ws.accept()
    await ws.close(code=code, reason=_close_reason(reason))


def _sortie_number(text: str) -> int | None:
    """The sortie id a path names, or None when it names none (``abc``, ``-1``, 10**30)."""
    if text.isascii() and text.isdigit() and len(text) <= len(str(2**63)):
        return int(text)
    return None


@router.websocket("/sorties/{sortie_id}/ws")
async def sortie_socket(ws: WebSocket, sortie_id: str) -> None:
    state: AppState = ws.app.state.spar
    if not _origin_allowed(ws, state):
        await _refuse(ws, CLOSE_FORBIDDEN, "cross-origin WebSocket refused")
        return
    token = _token(ws)
    try:
        principal, expires_at = await asyncio.to_thread(_principal, state, token)
    except PermissionError as exc:
        await _refuse(ws, CLOSE_UNAUTHENTICATED, str(exc))
        return
    if principal.role not in WS_ROLES:
        await _refuse(ws, CLOSE_FORBIDDEN, f"role {principal.role} cannot watch sorties")
        return
    # Text in the path, so that "abc" is an unknown sortie too (4404), not a handshake
    # refused by the path's validation.
    number = _sortie_number(sortie_id)
    run = state.manager.get(number) if number is not None else None
    if run is None and number is not None and token is not None:
        # Flown by another server on the same store: relayed there (server.owner_proxy).
        owner = await asyncio.to_thread(remote_owner, state, number)
        if owner is not None:
            await relay_socket(ws, owner, f"/api/sorties/{number}/ws", token)
            return
    if run is None:
        await _refuse(ws, CLOSE_UNKNOWN_SORTIE, f"sortie {sortie_id} is not live here")
        return
    await ws.accept()
    viewer = Viewer(run.resync_messages)
    conn = LiveConnection(
        ws, principal.token, principal.token_sha, principal.user_id, principal.role, expires_at
    )
    state.connections.add(conn)
    run.hub.add(viewer)
    run.viewer_joined(principal.user_id)
    sender = asyncio.create_task(_send_loop(ws, viewer))
    try:
        await ws.send_text(json.dumps(await asyncio.to_thread(_hello, state, run, principal)))
        for message in run.resync_messages():
            viewer.push_text(json.dumps(message))
        for kind, t, payload in run.current_frames():
            from server.sorties.hub import frame_message

            viewer.push_frame(kind, frame_message(kind, t, payload))
        await _receive_loop(ws, state, run, principal, viewer, conn)
    except WebSocketDisconnect:
        pass
    finally:
        sender.cancel()
        run.viewer_left(principal.user_id)
        run.hub.remove(viewer)
        state.connections.remove(conn)


def _principal(state: AppState, token: str | None) -> tuple[Principal, datetime]:
    """The socket's principal and its token's expiry (``PermissionError`` if refused)."""
    from fastapi import HTTPException

    with state.store.sessions() as session:
        try:
            principal = authenticate_token(session, token, via_cookie=False)
            return principal, token_expiry(session, principal.token)
        except HTTPException as exc:
            raise PermissionError(str(exc.detail)) from exc
        except AuthError as exc:
            raise PermissionError(str(exc)) from exc


def _hello(state: AppState, run: SortieRun, principal: Principal) -> dict[str, Any]:
    with state.store.sessions() as session:
        summary = summaries(session, [run.sortie_id])[0]
        sortie = sortie_public(summary, run).model_dump(mode="json")
    return {
        "type": "hello",
        "sortie": sortie,
        "user": {
            "id": principal.user_id,
            "username": principal.username,
            "role": str(principal.role),
        },
        "you_control": run.is_controller(principal.user_id),
    }


async def _send_loop(ws: WebSocket, viewer: Viewer) -> None:
    try:
        while True:
            texts, frames = await viewer.next_batch()
            for text in texts:
                await ws.send_text(text)
            for frame in frames:
                await ws.send_bytes(frame)
    except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
        return
    except Exception:  # a broken socket ends its own sender, nothing else
        log.debug("viewer send loop ended", exc_info=True)


async def _receive_loop(
    ws: WebSocket,
    state: AppState,
    run: SortieRun,
    principal: Principal,
    viewer: Viewer,
    conn: LiveConnection,
) -> None:
    while True:
        raw = await ws.receive()
        received_at = time.monotonic()  # a decision counts from here (its latency budget)
        if raw["type"] == "websocket.disconnect":
            return
        refused = conn.refusal()
        if refused is not None:
            await ws.close(code=refused[0], reason=refused[1])
            return
        data = raw.get("text")
        if data is None:
            data_bytes = raw.get("bytes") or b""
            if len(data_bytes) > MAX_MESSAGE_BYTES:
                await ws.close(code=CLOSE_TOO_BIG, reason="message too big")
                return
            await ws.close(code=CLOSE_NOT_JSON, reason="send JSON text messages")
            return
        if len(data.encode()) > MAX_MESSAGE_BYTES:
            await ws.close(code=CLOSE_TOO_BIG, reason=f"message over {MAX_MESSAGE_BYTES} bytes")
            return
        try:
            message = strict_json.loads(data)
        except json.JSONDecodeError as exc:  # NaN and Infinity included: JSON has neither
            await ws.close(code=CLOSE_NOT_JSON, reason=_close_reason(f"not JSON: {exc.msg}"))
            return
        if isinstance(message, dict) and message.get("type") in STORE_MESSAGES:
            reply = await asyncio.to_thread(_handle, run, principal, message, received_at)
        else:
            # Memory only (the gate's lock is held for microseconds): no hop to a thread.
            reply = _handle(run, principal, message, received_at)
        if reply is not None:
            viewer.push_text(json.dumps(reply))


def _handle(
    run: SortieRun, principal: Principal, message: Any, received_at: float
) -> dict[str, Any] | None:
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        return {"type": "error", "code": 422, "detail": "a message is an object with a 'type'"}
    kind = message["type"]
    t = message.get("t")
    try:
        if kind == "ping":
            return {"type": "pong"}
        if kind == "decide":
            body = DecisionIn.model_validate({k: v for k, v in message.items() if k != "type"})
            decision, executed = run.decide(
                principal.user_id, body.t, body.action, body.label, received_at=received_at
            )
            return {
                "type": "decided",
                "t": body.t,
                "executed": list(executed),
                "intervened": decision.intervened,
            }
        if kind == "answer":
            # A query's answer: {"t", "motion": [4 ints]} or {"t", "skip": true}.
            answer = AnswerIn.model_validate({k: v for k, v in message.items() if k != "type"})
            return answer_query(
                run, principal.user_id, answer.t, answer.motion, received_at=received_at
            )
        if kind == "countdown_stop":
            # t: the step the page showed (it may be behind); the stop applies to the
            # step open now all the same, and the viewers hear which one it stopped.
            if t is not None and (not isinstance(t, int) or isinstance(t, bool)):
                return {"type": "error", "code": 422, "detail": "countdown_stop: t is an integer"}
            run.stop_countdown(principal.user_id, t)
            return None
        if kind == "estop":
            run.estop(principal.username, principal.user_id)
            return None
    except ValidationError as exc:
        detail = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        return {"type": "error", "code": 422, "detail": detail, "t": t}
    except NotAQueryError as exc:
        return {"type": "error", "code": 422, "detail": str(exc), "t": t}
    except DecisionConflictError as exc:
        reply = {"type": "error", "code": 409, "detail": str(exc), "t": t}
        if exc.stop is not None:  # a late decision stopped the countdown it would have lost to
            reply |= {"countdown_stopped": True, "waiting_t": exc.stop.t}
        return reply
    except SortieStateError as exc:
        return {"type": "error", "code": 409, "detail": str(exc), "t": t}
    except NotInControlError as exc:
        return {"type": "error", "code": 403, "detail": str(exc), "t": t}
    return {"type": "error", "code": 422, "detail": f"unknown message type {kind!r}"}
