"""The fleet benchmark's processes: `spar serve` and `spar worker` on one PostgreSQL store.

Each server and each worker is its own process started as a deployment starts it (the
CLI, its own data directory, the database URL), so the figures include what crossing
processes costs: the store's locks, the leases, the relays between servers.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from server.embedded import free_port

REPO = Path(__file__).resolve().parent.parent
ADMIN_PASSWORD = "fleet-bench-admin-1"
LEASE_S = 5.0  # shorter than the default 10 s, so the chaos round ends sooner


class ServerProcess:
    """One `spar serve --no-map` on the shared store, logged in as the admin."""

    def __init__(self, db_url: str, data_dir: Path, *, max_live: int = 64) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        data_dir.mkdir(parents=True, exist_ok=True)
        env = {
            **os.environ,
            "PYTHONPATH": str(REPO),
            "SPAR_DATABASE_URL": db_url,
            "SPAR_DATA_DIR": str(data_dir),
            "SPAR_ADMIN_PASSWORD": ADMIN_PASSWORD,
            "SPAR_SERVER_LEASE_S": str(LEASE_S),
            "SPAR_MAX_LIVE_SORTIES": str(max_live),
        }
        argv = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(self.port)]
        self.proc = subprocess.Popen(
            [*argv, "--no-map"],
            env=env,
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.token: str | None = None

    def wait_ready(self, timeout_s: float = 400) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"spar serve on port {self.port} exited")
            try:
                if httpx.get(f"{self.url}/api/ready", timeout=2).json().get("ready"):
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        else:
            raise RuntimeError(f"spar serve on port {self.port} did not become ready")
        answer = httpx.post(
            f"{self.url}/api/auth/login",
            json={"username": "admin", "password": ADMIN_PASSWORD},
            timeout=30,
        )
        answer.raise_for_status()
        self.token = answer.json()["token"]

    def call(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        headers = {"Authorization": f"Bearer {self.token}"}
        answer = httpx.request(method, self.url + path, headers=headers, timeout=60, **kwargs)
        if answer.status_code >= 400:
            raise RuntimeError(f"{method} {path}: {answer.status_code} {answer.text[:300]}")
        return answer

    def create_sortie(self, **body: Any) -> int:
        return int(self.call("POST", "/api/sorties", json=body).json()["id"])

    def kill(self) -> None:
        """kill -9: no shutdown, no lease released."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=30)


def start_servers(db_url: str, root: Path, n: int) -> list[ServerProcess]:
    """``n`` servers, each with its own data directory, all ready and logged in."""
    servers = [ServerProcess(db_url, root / f"server-{i}") for i in range(n)]
    try:
        for server in servers:
            server.wait_ready()
    except BaseException:
        for server in servers:
            server.kill()
        raise
    return servers
