"""The real console server for the browser tests: `spar serve` on private ports against
a temporary SQLite data directory, plus HTTP helpers that speak its API as a script would."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

HTTP_PORTS = range(55501, 55520)  # 55500 is left for a person running the console by hand
MAP_PORTS = range(55521, 55540)
REPO_ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 20.0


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
    """A running `spar serve` and what the tests need to reach it."""

    base_url: str
    map_port: int
    data_dir: Path
    admin_password: str
    process: subprocess.Popen[bytes]
    log_path: Path
    tokens: dict[str, str] = field(default_factory=dict)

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

    def log_tail(self, lines: int = 40) -> str:
        """The end of the server's log, for failure messages."""
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return "\n".join(text.splitlines()[-lines:])


def start_console(data_dir: Path, admin_password: str, log_path: Path) -> LiveConsole:
    """Start `spar serve` on free private ports and wait until /api/ready says ready."""
    port = free_port(HTTP_PORTS)
    map_port = free_port(MAP_PORTS)
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO_ROOT),
        "SPAR_DATA_DIR": str(data_dir),
        "SPAR_ADMIN_PASSWORD": admin_password,
    }
    env.pop("SPAR_DATABASE_URL", None)
    log = log_path.open("wb")
    cmd = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(port)]
    cmd += ["--map-port", str(map_port)]
    process = subprocess.Popen(cmd, cwd=REPO_ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    console = LiveConsole(
        base_url=f"http://127.0.0.1:{port}",
        map_port=map_port,
        data_dir=data_dir,
        admin_password=admin_password,
        process=process,
        log_path=log_path,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(
                f"spar serve exited with {process.returncode}:\n{console.log_tail()}"
            )
        try:
            res = httpx.get(f"{console.base_url}/api/ready", timeout=2.0)
            if res.status_code == 200 and res.json().get("ready"):
                return console
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    stop_console(console)
    raise RuntimeError(f"spar serve not ready after {START_TIMEOUT_S:.0f} s:\n{console.log_tail()}")


def stop_console(console: LiveConsole) -> int:
    """Ctrl-C, as a person would; kill only if it does not stop in time. The exit code."""
    process = console.process
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)
    return process.returncode
