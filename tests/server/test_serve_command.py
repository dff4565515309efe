"""`spar serve` as a user runs it: first start, a flight, Ctrl-C, a clean end."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, text

from server.embedded import free_port
from tests.polling import wait_for

SPAR = Path(sys.executable).with_name("spar")
pytestmark = pytest.mark.timeout(180)


def _serve(data_dir: Path, port: int, map_port: int, **env: str) -> subprocess.Popen[str]:
    environ = {**os.environ, "SPAR_DATA_DIR": str(data_dir), **env}
    environ.pop("SPAR_DATABASE_URL", None)
    return subprocess.Popen(
        [str(SPAR), "serve", "--port", str(port), "--map-port", str(map_port)],
        env=environ,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_ready(url: str, proc: subprocess.Popen[str]) -> None:
    def ready() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"spar serve exited: {proc.stdout.read() if proc.stdout else ''}")
        try:
            return bool(httpx.get(f"{url}/api/ready", timeout=2).json().get("ready"))
        except httpx.HTTPError:
            return False

    wait_for(ready, 90, "spar serve to become ready", interval_s=0.3)


def _port_taken(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_first_start_prints_the_admin_password_once_and_ctrl_c_ends_sorties(tmp_path):
    port, map_port = free_port(), free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port, map_port)
    try:
        _wait_ready(url, proc)
        assert _port_taken(map_port)  # the map runs beside the console
        with httpx.Client(base_url=url, timeout=10) as c:
            page = c.get("/")
            assert page.status_code == 200 and "SPAR" in page.text
            assert c.get("/api/console").status_code == 401
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    match = re.findall(r"created user 'admin' with password (\S+)", out)
    assert len(match) == 1
    password = match[0]
    assert proc.returncode == 0, out
    assert password not in (tmp_path / "spar.db").read_bytes().decode("latin-1")
    assert not _port_taken(port) and not _port_taken(map_port)

    # Second start: no new password; a sortie flies and Ctrl-C ends it with a reason.
    proc = _serve(tmp_path, port, map_port)
    try:
        _wait_ready(url, proc)
        with httpx.Client(base_url=url, timeout=10) as c:
            token = c.post(
                "/api/auth/login", json={"username": "admin", "password": password}
            ).json()["token"]
            c.headers["Authorization"] = f"Bearer {token}"
            sid = c.post(
                "/api/sorties", json={"preset": "easy", "mode": "auto", "step_hz": 20}
            ).json()["id"]
            c.post(f"/api/sorties/{sid}/start")
            wait_for(
                lambda: c.get(f"/api/sorties/{sid}").json()["steps"] >= 5,
                30,
                "5 steps flown",
                interval_s=0.2,
            )
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "created user" not in out
    engine = create_engine(f"sqlite:///{tmp_path / 'spar.db'}")
    with engine.connect() as conn:
        ended, notes = conn.execute(
            text("SELECT ended_at, notes FROM sorties WHERE id = :i"), {"i": sid}
        ).one()
        steps = conn.execute(
            text("SELECT count(*), max(t) FROM steps WHERE sortie_id = :i"), {"i": sid}
        ).one()
    engine.dispose()
    assert ended is not None and notes == "server shutdown"
    assert steps[0] >= 5 and steps[1] == steps[0] - 1  # no gap, nothing half-written


def test_busy_ports_and_bad_options_are_refused_with_a_message(tmp_path):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        busy = held.getsockname()[1]
        proc = subprocess.run(
            [str(SPAR), "serve", "--port", str(busy), "--map-port", str(free_port())],
            env={**os.environ, "SPAR_DATA_DIR": str(tmp_path)},
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 2 and "already in use" in proc.stderr
    proc = subprocess.run(
        [str(SPAR), "serve", "--port", "70000"],
        env={**os.environ, "SPAR_DATA_DIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "error:" in proc.stderr


def test_the_pre_flight_satellite_minimum_is_an_option_checked_at_start(tmp_path):
    import typer
    from typer.testing import CliRunner

    from server.cli.serve_command import serve_command
    from server.settings import ServerSettings
    from server.sorties.vehicles import mavlink_settings

    app = typer.Typer()
    app.command()(serve_command)
    result = CliRunner().invoke(
        app, ["--data-dir", str(tmp_path), "--no-map", "--min-satellites", "65"]
    )
    assert result.exit_code == 2
    assert "min_satellites: Input should be less than or equal to 64" in result.output
    settings = ServerSettings(vehicle="mavlink-sim", min_satellites=12, data_dir=tmp_path)
    flight = mavlink_settings(settings)
    assert flight is not None and flight.min_satellites == 12
