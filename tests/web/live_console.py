"""The real console server for the browser tests: the app `spar serve` builds, served by
uvicorn in a thread of the test process on private ports against a temporary SQLite
data directory (in-process, so a test can also look at what the 3-D map holds), plus
HTTP helpers that speak its API as a script would."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import uvicorn
from fastapi import FastAPI
from pydantic import SecretStr

from server.app import create_app
from server.console_app import console_observers
from server.settings import ServerSettings
from server.state import AppState

HTTP_PORTS = range(55501, 55520)  # 55500 is left for a person running the console by hand
MAP_PORTS = range(55521, 55540)
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0


def port_is_free(port: int) -> bool:
    """Whether nothing listens on 127.0.0.1:``port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_port(ports: range) -> int:
    """The first port of ``ports`` nobody listens on."""
    for port in ports:
        if port_is_free(port):
            return port
    raise RuntimeError(f"no free port in {ports.start}..{ports.stop - 1}")


@dataclass
class LiveConsole:
    """A running console and what the tests need to reach it."""

    base_url: str
    port: int
    map_port: int
    data_dir: Path
    app: FastAPI
    server: uvicorn.Server
    thread: threading.Thread
    tokens: dict[str, str] = field(default_factory=dict)

    @property
    def state(self) -> AppState:
        """What the running app holds (store, sorties, the map)."""
        state: AppState = self.app.state.spar
        return state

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


def start_console(data_dir: Path, admin_password: str) -> LiveConsole:
    """Build the app as `spar serve` does, serve it on free private ports, wait until
    /api/ready says ready."""
    port = free_port(HTTP_PORTS)
    map_port = free_port(MAP_PORTS)
    settings = ServerSettings(
        host="127.0.0.1",
        port=port,
        map_port=map_port,
        data_dir=data_dir,
        database_url=None,
        admin_password=SecretStr(admin_password),
        _env_file=None,  # type: ignore[call-arg]  # a developer's .env must not leak in
    )
    app = create_app(settings, observer_factory=console_observers(settings), announce=False)
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="spar-console", daemon=True)
    thread.start()
    console = LiveConsole(
        base_url=f"http://127.0.0.1:{port}",
        port=port,
        map_port=map_port,
        data_dir=data_dir,
        app=app,
        server=server,
        thread=thread,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if not thread.is_alive():
            raise RuntimeError("the console server stopped during start-up (see the log above)")
        try:
            res = httpx.get(f"{console.base_url}/api/ready", timeout=2.0)
            if res.status_code == 200 and res.json().get("ready"):
                return console
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    stop_console(console)
    raise RuntimeError(f"the console was not ready after {START_TIMEOUT_S:.0f} s")


def stop_console(console: LiveConsole) -> None:
    """Ask uvicorn to exit (the lifespan ends open sorties) and wait for its thread."""
    console.server.should_exit = True
    console.thread.join(timeout=STOP_TIMEOUT_S)
    if console.thread.is_alive():
        raise RuntimeError(f"the console server did not stop within {STOP_TIMEOUT_S:.0f} s")
