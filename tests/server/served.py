"""`spar serve` and `spar worker` as their own processes on one PostgreSQL store, for the
tests of several servers (tests/server/test_two_servers.py, tests/web/test_two_servers.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx

from server.embedded import free_port
from tests.polling import wait_for

SPAR = Path(sys.executable).with_name("spar")
PASSWORD = "two-servers-admin-1"
LEASE_S = 2.0


class Served:
    def __init__(self, db_url: str, data_dir: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "SPAR_DATABASE_URL": db_url,
            "SPAR_DATA_DIR": str(data_dir),
            "SPAR_ADMIN_PASSWORD": PASSWORD,
            "SPAR_SERVER_LEASE_S": str(LEASE_S),
        }
        self.proc = subprocess.Popen(
            [str(SPAR), "serve", "--port", str(self.port), "--no-map"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    def wait_ready(self) -> None:
        def ready() -> bool:
            assert self.proc.poll() is None, "spar serve exited"
            try:
                return bool(httpx.get(f"{self.url}/api/ready", timeout=2).json().get("ready"))
            except httpx.HTTPError:
                return False

        wait_for(ready, 120, "spar serve to become ready", interval_s=0.3)

    def client(self) -> httpx.Client:
        token = httpx.post(
            f"{self.url}/api/auth/login",
            json={"username": "admin", "password": PASSWORD},
            timeout=20,
        ).json()["token"]
        return httpx.Client(
            base_url=self.url, timeout=20, headers={"Authorization": f"Bearer {token}"}
        )

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=30)


def spawn_worker(db_url: str, data_dir: Path, name: str) -> subprocess.Popen[bytes]:
    """`spar worker` on its own data directory (it needs only the database), small gate."""
    data_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "SPAR_DATA_DIR": str(data_dir)}
    argv = [str(SPAR), "worker", "--db", db_url, "--name", name, "--gate-rivers", "1"]
    argv += ["--gate-ics", "1", "--gate-floor", "0", "--min-interventions", "1"]
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
