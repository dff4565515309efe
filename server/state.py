"""What a running server holds: settings, store, live sorties, the map, the login limiter."""

from __future__ import annotations

import asyncio
import threading
from dataclasses import dataclass, field
from typing import Any

from server.bootstrap import Store
from server.security import LoginLimiter
from server.settings import ServerSettings
from server.sorties.manager import SortieManager


@dataclass
class ConnectionRegistry:
    """Open WebSockets by token hash, so a revoked token's connections close at once."""

    _by_token: dict[str, set[Any]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, token_sha: str, ws: Any) -> None:
        with self._lock:
            self._by_token.setdefault(token_sha, set()).add(ws)

    def remove(self, token_sha: str, ws: Any) -> None:
        with self._lock:
            conns = self._by_token.get(token_sha)
            if conns is not None:
                conns.discard(ws)
                if not conns:
                    del self._by_token[token_sha]

    def take(self, token_shas: list[str]) -> list[Any]:
        """Forget and return the connections of these tokens (to be closed)."""
        with self._lock:
            out: list[Any] = []
            for sha in token_shas:
                out.extend(self._by_token.pop(sha, ()))
            return out


@dataclass
class AppState:
    """Built by the lifespan; reached by routes through ``server.deps``."""

    settings: ServerSettings
    store: Store
    manager: SortieManager
    limiter: LoginLimiter
    event_loop: asyncio.AbstractEventLoop
    map_server: Any = None  # server.map.MapServer when the map is enabled
    connections: ConnectionRegistry = field(default_factory=ConnectionRegistry)
