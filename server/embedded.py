"""The console served from a background thread on loopback: for tests, benchmarks and
embedding (a notebook, a simulator harness) where ``spar serve`` would be a subprocess."""

from __future__ import annotations

import secrets
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import uvicorn
from fastapi import FastAPI

from server.app import create_app
from server.settings import ServerSettings
from server.sorties.manager import ObserverFactory
from server.state import AppState


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    url: str
    ws_url: str
    settings: ServerSettings
    app: FastAPI
    admin_password: str

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=10)

    def login(self, username: str, password: str) -> str:
        with self.client() as c:
            r = c.post("/api/auth/login", json={"username": username, "password": password})
            r.raise_for_status()
            return str(r.json()["token"])

    @property
    def state(self) -> AppState:
        """The running server's state (its store, sorties), for checks and tools."""
        state: AppState = self.app.state.spar
        return state


@contextmanager
def live_server(
    data_dir: Path,
    *,
    admin_password: str | None = None,
    observer_factory: ObserverFactory | None = None,
    port: int | None = None,
    **overrides: object,
) -> Iterator[LiveServer]:
    """Serve the console on loopback ``port`` (a free one when not given) until the block
    ends (no map unless ``map_enabled=True`` is given). A new store's admin gets
    ``admin_password`` (random when not given; ``LiveServer.admin_password`` says which)."""
    port = port if port is not None else free_port()
    password = admin_password or secrets.token_urlsafe(12)
    values: dict[str, object] = {
        "data_dir": data_dir,
        "port": port,
        "map_enabled": False,
        "admin_password": password,
        "decision_timeout_s": 30.0,
        "sqlite_synchronous": "NORMAL",
    }
    values.update(overrides)
    settings = ServerSettings.model_validate(values)
    app = create_app(settings, announce=False, observer_factory=observer_factory)
    server = uvicorn.Server(
        uvicorn.Config(
            app,
            host="127.0.0.1",
            port=port,
            log_level="warning",
            ws="websockets-sansio",
            proxy_headers=False,  # as `spar serve`: only SPAR_TRUSTED_PROXIES are believed
        )
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the console server did not start")
        time.sleep(0.02)
    try:
        yield LiveServer(
            f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}", settings, app, password
        )
    finally:
        server.should_exit = True
        thread.join(30)
