"""Open WebSockets and whether their tokens still admit them.

A socket's token is checked once, when it connects. After that the decision path reads
only memory (``LiveConnection.refusal``): a database read per message cost more than
the whole decision -> command budget (ARCHITECTURE.md, 5 ms). What can end a token's
right to a socket reaches it two ways:

- in this process (logout, ``DELETE /api/tokens/{id}``, disabling a user, a role
  change): the route calls ``close_connections`` right after its commit, so the very
  next message is refused and the socket closes;
- from anywhere else (``spar users revoke-token`` in a shell, another server on the
  same database, a token that expires): ``recheck_tokens`` reads every open socket's
  token twice a second (``ServerSettings.token_recheck_s``) and closes those that no
  longer pass. Expiry is also checked in memory on every message.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from storage.errors import AuthError
from storage.models import Role
from storage.models.base import utcnow

CLOSE_UNAUTHENTICATED = 4401
CLOSE_FORBIDDEN = 4403


@dataclass(eq=False)
class LiveConnection:
    """One open WebSocket: its socket, its token (and its hash), user, role and expiry."""

    ws: Any
    token: str
    token_sha: str
    user_id: int
    role: Role
    expires_at: datetime
    closed: tuple[int, str] | None = None  # (close code, reason) once it must close

    def refusal(self) -> tuple[int, str] | None:
        """Why this socket may not act any more (None while its token still admits it)."""
        if self.closed is not None:
            return self.closed
        if utcnow() >= self.expires_at:
            return CLOSE_UNAUTHENTICATED, f"API token expired at {self.expires_at.isoformat()}"
        return None


@dataclass
class ConnectionRegistry:
    """The open WebSockets, by token hash (so revoking a token closes its sockets)."""

    _by_token: dict[str, set[LiveConnection]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, conn: LiveConnection) -> None:
        with self._lock:
            self._by_token.setdefault(conn.token_sha, set()).add(conn)

    def remove(self, conn: LiveConnection) -> None:
        with self._lock:
            conns = self._by_token.get(conn.token_sha)
            if conns is not None:
                conns.discard(conn)
                if not conns:
                    del self._by_token[conn.token_sha]

    def take(self, token_shas: Collection[str], code: int, reason: str) -> list[LiveConnection]:
        """Mark the connections of these tokens as refused, forget and return them."""
        with self._lock:
            out: list[LiveConnection] = []
            for sha in token_shas:
                out.extend(self._by_token.pop(sha, ()))
        for conn in out:
            conn.closed = (code, reason)
        return out

    def tokens(self) -> dict[str, str]:
        """The token of each open token hash."""
        with self._lock:
            return {sha: next(iter(c)).token for sha, c in self._by_token.items() if c}

    def __len__(self) -> int:
        with self._lock:
            return sum(len(c) for c in self._by_token.values())


def close_connections(
    registry: ConnectionRegistry,
    loop: asyncio.AbstractEventLoop,
    token_shas: Collection[str],
    reason: str,
    code: int = CLOSE_UNAUTHENTICATED,
) -> int:
    """Refuse and close every WebSocket opened with one of these tokens, from any thread;
    how many there were."""
    conns = registry.take(token_shas, code, reason)
    for conn in conns:
        asyncio.run_coroutine_threadsafe(_close(conn.ws, code, reason), loop)
    return len(conns)


async def _close(ws: Any, code: int, reason: str) -> None:
    from starlette.websockets import WebSocketState

    with contextlib.suppress(Exception):
        if ws.application_state != WebSocketState.DISCONNECTED:
            await ws.close(code=code, reason=reason)


def recheck_tokens(
    registry: ConnectionRegistry,
    loop: asyncio.AbstractEventLoop,
    check: Callable[[str], Role],
    allowed: Collection[Role],
) -> int:
    """Close the sockets whose token ``check`` now refuses (``AuthError``: revoked,
    expired, disabled, unknown) or whose user's role is no longer ``allowed``; ``check``
    maps a token to its user's current role. How many sockets were closed."""
    closed = 0
    for sha, token in registry.tokens().items():
        try:
            role = check(token)
        except AuthError as exc:
            closed += close_connections(registry, loop, [sha], str(exc))
            continue
        if role not in allowed:
            reason = f"your role is now {role}, which cannot watch sorties"
            closed += close_connections(registry, loop, [sha], reason, CLOSE_FORBIDDEN)
    return closed
