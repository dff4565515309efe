"""The real console server for the browser tests: the app `spar serve` builds (with its
3-D map), served by uvicorn in a thread of the test process (server.embedded) on private
ports against a temporary SQLite data directory, so a test can also look at what the
map holds; plus HTTP helpers that speak its API as a script would."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from server.embedded import LiveServer, live_server
from server.state import AppState
from tests.ports import first_free_port


def _ports(variable: str, default: range) -> range:
    """A port range from ``variable`` ("first-last", for several people sharing a machine)."""
    value = os.environ.get(variable)
    if not value:
        return default
    first, _, last = value.partition("-")
    return range(int(first), int(last) + 1)


# 55500 is left for a person running the console by hand.
HTTP_PORTS = _ports("SPAR_TEST_HTTP_PORTS", range(55501, 55520))
MAP_PORTS = _ports("SPAR_TEST_MAP_PORTS", range(55521, 55540))


@dataclass
class LiveConsole:
    """A running console and what the tests need to reach it."""

    base_url: str
    map_port: int
    data_dir: Path
    live: LiveServer
    tokens: dict[str, str] = field(default_factory=dict)

    @property
    def state(self) -> AppState:
        """What the running app holds (store, sorties, the map)."""
        return self.live.state

    def client(self, username: str | None = None) -> httpx.Client:
        """An HTTP client, authenticated with a bearer token when ``username`` is given."""
        headers = {}
        if username is not None:
            headers["Authorization"] = f"Bearer {self.tokens[username]}"
        return httpx.Client(base_url=self.base_url, headers=headers, timeout=15.0)

    def login(self, username: str, password: str) -> str:
        """Log in over REST and remember the bearer token under ``username``."""
        with self.client() as http:
            res = http.post("/api/auth/login", json={"username": username, "password": password})
        res.raise_for_status()
        token = str(res.json()["token"])
        self.tokens[username] = token
        return token

    def call(self, username: str, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One request as ``username`` (bearer: no CSRF header needed)."""
        with self.client(username) as http:
            return http.request(method, path, **kwargs)


@contextmanager
def running_console(data_dir: Path, admin_password: str) -> Iterator[LiveConsole]:
    """The app `spar serve` builds (map included), served in a thread on free private
    ports until the block ends; the lifespan then ends open sorties and stops the map."""
    port = first_free_port(HTTP_PORTS)
    map_port = first_free_port(MAP_PORTS)
    with live_server(
        data_dir,
        admin_password=admin_password,
        port=port,
        map_enabled=True,
        map_port=map_port,
        sqlite_synchronous="FULL",
    ) as live:
        yield LiveConsole(base_url=live.url, map_port=map_port, data_dir=data_dir, live=live)
