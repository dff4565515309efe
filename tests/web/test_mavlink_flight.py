"""An overseer flies a MAVLink drone from the browser, end to end over real links.

The vehicle simulator runs as its own process (``python -m core.vehicle``, which is
``spar vehicle-sim``): MAVLink over UDP on
loopback, its camera as an MJPEG stream, every command and setpoint it receives logged
to a file. The console is ``spar serve --vehicle mavlink --url udpin://... --video
http://.../fpv.mjpg --site ...`` for a site imported with ``spar sites import``, so MAVSDK,
the freshest-frame reader, the OpenCV water segmenter and the site's geofence are the
real ones. From the page the overseer takes off, flies 20 gate-mode steps (the space
bar approves; overrides from the pad's buttons and from the keys) and lands. Then every
step is in the store, and the setpoints the vehicle logged are exactly the waypoints
the decisions asked for, in order.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import typer
from playwright.sync_api import Browser, Page, expect
from typer.testing import CliRunner

from core.actions import ActionSwitches, effective_action
from core.sim import RiverEnv
from core.sim.kinematics import Pose, apply_action, wrap_angle
from core.vehicle import FIELD_STEP_SIZES, SimSettings
from server.cli.db_command import db_app
from server.cli.sites_command import sites_app
from server.embedded import live_server
from tests.ports import port_is_free
from tests.web.conftest import MAP_PAGE, steps_of, wait_for
from tests.web.console_pages import (
    log_in,
    open_page,
    override_with_pad,
    proposed_action,
    shoot,
    wait_executed,
    wait_open_step,
)
from tests.web.live_console import LiveConsole

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]

ROOT = Path(__file__).resolve().parents[2]
# The drone tests' private ports: MAVLink over UDP, then the FPV stream, the console, its map.
UDP_PORTS, TCP_PORTS = range(18200, 18210), range(18210, 18260)
PRESET, RIVER_SEED, IC_SEED = "easy", 4, 2
SITE = "sim-river-4"
N_STEPS = 20
PAD_OVERRIDES = {2: [1, 0, 0, 1], 9: [1, 1, 0, 2]}  # yaw left + forward; forward + right
KEY_OVERRIDES = {5: ("d", [1, 2, 1, 1]), 14: ("i", [1, 1, 0, 1])}  # yaw right; forward


def site_geojson() -> dict[str, Any]:
    """The simulator's river as a surveyed site: its centre line (WGS-84 through the
    simulator's geodetic origin) with a generous width, launched from the local origin."""
    river = RiverEnv(preset=PRESET, river_seed=RIVER_SEED).river
    origin = SimSettings().origin

    def lon_lat(x: float, y: float) -> list[float]:
        lat, lon = origin.to_geodetic(x, y)
        return [lon, lat]

    line = [lon_lat(float(x), float(y)) for x, y in river.centerline[::4]]
    return {
        "type": "FeatureCollection",
        "name": SITE,
        "features": [
            {
                "type": "Feature",
                "properties": {"role": "launch"},
                "geometry": {"type": "Point", "coordinates": [*lon_lat(0.0, 0.0), origin.alt_m]},
            },
            {
                "type": "Feature",
                "properties": {"width_m": 3.0 * float(river.widths.max())},
                "geometry": {"type": "LineString", "coordinates": line},
            },
        ],
    }


def spar(command: typer.Typer, *args: str) -> None:
    """``spar <command> ARGS`` in this process (another interpreter: seconds of imports)."""
    result = CliRunner().invoke(command, list(args))
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def drone(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Drone]:
    """The console on a MAVLink vehicle, the vehicle's process and its command log."""
    # Free TCP ports (a previous run's may linger in TIME_WAIT), and a free UDP one.
    fpv_port, http_port, map_port = [p for p in TCP_PORTS if port_is_free(p)][:3]
    mavlink_port = next(p for p in UDP_PORTS if port_is_free(p, udp=True))
    data_dir = tmp_path_factory.mktemp("drone")
    log_path = data_dir / "vehicle-log.jsonl"
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "core.vehicle",  # what `spar vehicle-sim` runs, without the CLI's imports
            "--url",
            f"udpout:127.0.0.1:{mavlink_port}",
            "--preset",
            PRESET,
            "--river-seed",
            str(RIVER_SEED),
            "--ic-seed",
            str(IC_SEED),
            "--speed",
            "30",  # m/s: a 10 m step in a third of a second
            "--video-port",
            str(fpv_port),
            "--log",
            str(log_path),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        cwd=ROOT,
        text=True,
    )
    try:
        # While the simulator boots: the store and the site, through the CLI.
        site_file = data_dir / "site.geojson"
        site_file.write_text(json.dumps(site_geojson()))
        spar(db_app, "upgrade", "--data-dir", str(data_dir))
        spar(sites_app, "import", str(site_file), "--data-dir", str(data_dir))
        wait_for(lambda: not port_is_free(fpv_port) or sim.poll() is not None, 60, "the FPV")
        assert sim.poll() is None, "the vehicle simulator exited"
        password = secrets.token_urlsafe(12)
        with live_server(
            data_dir,
            admin_password=password,
            port=http_port,
            map_enabled=True,
            map_port=map_port,
            vehicle="mavlink",
            vehicle_url=f"udpin://127.0.0.1:{mavlink_port}",
            video=f"http://127.0.0.1:{fpv_port}/fpv.mjpg",
            site=SITE,
            sqlite_synchronous="FULL",
        ) as live:
            console = LiveConsole(live.url, map_port, data_dir, live)
            console.login("admin", password)
            body = {"username": "olga", "role": "overseer", "password": password}
            assert console.call("admin", "POST", "/api/users", json=body).status_code == 201
            console.login("olga", password)
            yield Drone(console, sim, log_path, password)
    finally:
        assert sim.stdin is not None
        sim.stdin.close()  # the simulator stops with its stdin
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()


@dataclass
class Drone:
    console: LiveConsole
    sim: subprocess.Popen[str]  # faults on its stdin (lose-gps, regain-gps, ...)
    log_path: Path
    password: str

    def fault(self, line: str) -> None:
        assert self.sim.stdin is not None
        self.sim.stdin.write(line + "\n")
        self.sim.stdin.flush()


def logged(log_path: Path, kind: str) -> list[dict[str, Any]]:
    lines = log_path.read_text().splitlines()
    return [r["detail"] for r in map(json.loads, lines) if r["kind"] == kind]


def override_with_keys(page: Page, key: str) -> None:
    """Compose with one key (the other branches hold) and send it with Enter."""
    page.keyboard.press(key)
    expect(page.locator("#composed")).to_contain_text("override:")
    page.keyboard.press("Enter")


def test_take_off_fly_20_steps_and_land_from_the_browser(browser: Browser, drone: Drone) -> None:
    console, log_path, password = drone.console, drone.log_path, drone.password
    # The admin tuned the segmenter: the new sortie flies (and stores) the tuned values.
    tuned = console.call("admin", "PUT", "/api/segmenter", json={"hue_min": 84})
    assert tuned.status_code == 200, tuned.text
    errors: list[str] = []
    page = open_page(browser, console.base_url, errors)
    # viser renders WebGL in software: a core's worth of CPU; the map is checked below.
    page.context.route(MAP_PAGE, lambda route: route.abort())
    log_in(page, "olga", password)
    page.goto("/overseer.html")
    page.select_option("#c-mode", "gate")
    page.click("#create-form button[type=submit]")
    page.wait_for_url("**/overseer.html?sortie=*")
    sortie_id = int(page.url.rsplit("=", 1)[1])
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    # A real vehicle flies its site, not a seeded river: the top bar names the site.
    expect(page.locator("#f-vehicle")).to_have_text(f"mavlink at {SITE}")

    # Connected and on the ground: the panel shows the telemetry, Start waits.
    expect(page.locator("#vehicle-panel")).to_be_visible()
    expect(page.get_by_test_id("gps")).to_have_text("3d · 14 sats (min 9)")
    expect(page.get_by_test_id("flying")).to_have_text("on the ground")
    expect(page.get_by_test_id("flight-mode")).to_contain_text("disarmed")
    expect(page.get_by_test_id("vehicle-link")).to_contain_text("link ok")
    expect(page.locator("#preflight-note")).to_have_text(
        "pre-flight checks pass: ready to take off"
    )
    expect(page.locator("#btn-start")).to_be_disabled()
    expect(page.locator("#segmenter-used")).to_contain_text("segmenter: opencv-water (hue_min 84,")
    # No GPS: the take-off is refused before it is asked, and the page says why.
    drone.fault("lose-gps")
    expect(page.locator("#preflight-note")).to_contain_text(
        "take-off refused until: no 3-D GPS fix (fix: no_fix); 3 satellites < 9 required"
    )
    expect(page.locator("#btn-takeoff")).to_be_disabled()
    expect(page.get_by_test_id("gps")).to_have_text("no_fix · 3 sats (min 9)")
    shoot(page, "mavlink-no-gps")
    drone.fault("regain-gps")
    expect(page.locator("#btn-takeoff")).to_be_enabled()
    shoot(page, "mavlink-on-the-ground")
    assert logged(log_path, "setpoint") == []  # nothing was sent before the take-off

    page.click("#btn-takeoff")
    expect(page.get_by_test_id("flying")).to_have_text("airborne", timeout=40_000)
    expect(page.get_by_test_id("flight-mode")).to_contain_text("OFFBOARD · armed")
    expect(page.get_by_test_id("position")).to_contain_text("z 8.0 m")  # hovers at 8 m
    page.click("#btn-start")

    executed: dict[int, list[int]] = {}
    for t in range(N_STEPS):
        wait_open_step(page, t, timeout_ms=30_000)
        if t in PAD_OVERRIDES:
            override_with_pad(page, PAD_OVERRIDES[t])
            executed[t] = PAD_OVERRIDES[t]
        elif t in KEY_OVERRIDES:
            key, action = KEY_OVERRIDES[t]
            override_with_keys(page, key)
            executed[t] = action
        else:
            executed[t] = proposed_action(page)
            page.keyboard.press("Space")
        wait_executed(page, t, timeout_ms=30_000)
    shoot(page, "mavlink-20-steps")

    page.click("#btn-land")
    expect(page.get_by_test_id("state")).to_contain_text("PAUSED")
    expect(page.get_by_test_id("flying")).to_have_text("on the ground", timeout=40_000)
    expect(page.get_by_test_id("flight-mode")).to_contain_text("disarmed")
    expect(page.locator("#btn-resume")).to_be_disabled()  # grounded: take off first
    shoot(page, "mavlink-landed")
    page.click("#btn-stop")
    expect(page.get_by_test_id("state")).to_contain_text("ENDED")

    # Every step stored, as decided from the browser, with its frames and telemetry.
    steps = steps_of(console, "olga", sortie_id)["items"]
    assert [s["t"] for s in steps] == list(range(N_STEPS))
    assert {s["t"]: s["executed_action"] for s in steps} == executed
    overridden = {s["t"] for s in steps if s["intervened"]}
    assert overridden == set(PAD_OVERRIDES) | set(KEY_OVERRIDES)
    assert all(s["decided_by"] == "olga" and s["rgb_frame"] and s["mask_frame"] for s in steps)
    assert all(s["pose"] is not None and s["pose"]["z"] > 2.0 for s in steps)

    # The vehicle's side: armed, took off, landed once each; the setpoints it received
    # are the offboard entry point, then exactly one per step that moves, in order.
    commands = [(c["name"], c["result"]) for c in logged(log_path, "command")]
    for name in ("arm", "takeoff", "land"):
        assert commands.count((name, 0)) == 1, commands
    setpoints = logged(log_path, "setpoint")
    p = setpoints[0]
    pose = Pose(p["x"], p["y"], p["z"], p["yaw"])
    expected = []
    for t in range(N_STEPS):
        flown = effective_action(executed[t], ActionSwitches())
        new = apply_action(pose, flown, FIELD_STEP_SIZES)
        if new != pose:
            expected.append(new)
        pose = new
    assert len(setpoints) - 1 == len(expected)
    for got, want in zip(setpoints[1:], expected, strict=True):
        assert math.dist((got["x"], got["y"], got["z"]), (want.x, want.y, want.z)) < 1e-3
        assert abs(wrap_angle(got["yaw"] - want.yaw)) < 1e-3

    # The sortie stored the segmenter it flew with; the map drew the imported site.
    sortie = console.call("olga", "GET", f"/api/sorties/{sortie_id}").json()
    assert sortie["site"] == SITE
    assert sortie["segmenter"]["name"] == "opencv-water"
    assert sortie["segmenter"]["params"]["hue_min"] == 84
    assert console.call("admin", "PUT", "/api/segmenter", json={"hue_min": 88}).status_code == 200
    again = console.call("olga", "GET", f"/api/sorties/{sortie_id}").json()
    assert again["segmenter"]["params"]["hue_min"] == 84  # what it flew with, for good
    map_server = console.state.map_server
    assert map_server is not None  # this console runs with its map
    names = set(map_server.viser_server.scene._handle_from_node_name)
    assert f"/sorties/{sortie_id}/river/main/centerline" in names
    assert f"/sorties/{sortie_id}/river/corridor/0_wall" in names
    page.context.close()
    assert not errors, f"uncaught script errors: {errors}"
