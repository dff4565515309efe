"""A sortie flown over real MAVLink from the console: `spar serve --vehicle mavlink-sim`.

The server starts the MAVLink vehicle simulator in process (loopback UDP on a port of the
drone's reserved range), connects through MAVSDK, takes off, and flies the gate's
decisions as offboard setpoints; failsafes pause the sortie and are stored.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy import select

from core.actions import effective_action
from core.sim.kinematics import Pose, apply_action
from server.embedded import LiveServer, live_server
from storage.models import FailsafeEvent, Sortie, Step, Vehicle
from tests.polling import wait_for
from tests.server.conftest import ADMIN_PASSWORD

pytestmark = pytest.mark.timeout(120)
SIM_PORT = 55465


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with live_server(
        tmp_path_factory.mktemp("mavlink-console"),
        admin_password=ADMIN_PASSWORD,
        vehicle="mavlink-sim",
        vehicle_url=str(SIM_PORT),
    ) as live:
        yield live


def post(server, token, path, **body):
    with server.client(token) as c:
        return c.post(path, json=body or None)


def create(server, token, **body):
    return post(server, token, "/api/sorties", preset="easy", river_seed=4, ic_seed=2, **body)


def stored(server, model, sortie_id):
    with server.state.store.sessions() as s:
        return list(s.scalars(select(model).where(model.sortie_id == sortie_id).order_by(model.id)))


def test_a_gate_sortie_flies_over_mavlink_and_every_setpoint_is_a_decision(
    server, tokens, open_socket
):
    r = create(server, tokens.overseer, mode="gate")
    assert r.status_code == 201, r.text
    sortie = r.json()
    assert sortie["vehicle"] == "mavlink-sim"
    assert sortie["site"] is None  # the simulator's river, named by its preset and seed
    flight = server.state.manager.flight(sortie["id"])
    assert flight is not None and flight.link.sim is not None
    sim, vehicle = flight.link.sim, flight.link.vehicle
    # Connected, on the ground: nothing flies before the take-off command.
    assert not sim.armed and sim.pose.z_m == 0.0 and not flight.airborne
    on_ground = post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/start")
    assert on_ground.status_code == 409 and "take off first" in on_ground.json()["detail"]
    # Only an admin or the overseer in control commands the take-off.
    other = post(server, tokens.overseer2, f"/api/sorties/{sortie['id']}/takeoff")
    assert other.status_code == 409 and "in control" in other.json()["detail"]
    r = post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/takeoff")
    assert r.status_code == 200, r.text
    assert r.json()["airborne"] and r.json()["armed"] and r.json()["preflight"] == []
    assert sim.armed and sim.pose.z_m > 7.0  # took off after the pre-flight checks
    again = post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/takeoff")
    assert again.status_code == 409 and "already airborne" in again.json()["detail"]
    # Auto mode needs the built-in simulator; one MAVLink sortie at a time.
    refused = create(server, tokens.overseer, mode="auto")
    assert refused.status_code == 422 and "built-in simulator" in refused.json()["detail"]
    busy = create(server, tokens.overseer2, mode="gate")
    assert busy.status_code == 409 and "flying another sortie" in busy.json()["detail"]

    ws = open_socket(sortie["id"], tokens.overseer)
    ws.next("hello")
    assert post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/start").status_code == 200
    start = vehicle._target or vehicle.pose
    pose = Pose(start.x_m, start.y_m, start.z_m, start.yaw_rad)
    before = len(sim.events("setpoint"))
    overrides = {1: [1, 1, 0, 1], 4: [1, 0, 1, 1], 6: [2, 1, 1, 1]}
    expected = []
    for t in range(8):
        proposal = ws.next("proposal", where=lambda m, t=t: m["t"] == t)
        ws.send(type="decide", t=t, action=overrides.get(t))
        step = ws.next("step", where=lambda m, t=t: m["t"] == t, timeout=20)
        executed = overrides.get(t, proposal["action"])
        assert step["executed"] == executed
        new = apply_action(
            pose, effective_action(executed, vehicle.config.switches), vehicle.config.step_sizes
        )
        if new != pose:
            expected.append(new)
        pose = new
    seen = sim.events("setpoint")[before:]
    assert len(seen) == len(expected)
    for got, want in zip(seen, expected, strict=True):
        assert abs(got.detail["x"] - want.x) < 1e-3 and abs(got.detail["y"] - want.y) < 1e-3
        assert abs(got.detail["z"] - want.z) < 1e-3
    steps = stored(server, Step, sortie["id"])
    assert len(steps) == 8 and [s.t for s in steps if s.intervened] == sorted(overrides)
    assert all(s.rgb_frame and s.mask_frame for s in steps)
    # The link's telemetry is stored with each step: local pose and WGS-84 position.
    assert all(s.lat_deg is not None and abs(s.lat_deg - 47.3977) < 0.01 for s in steps)
    assert all(s.z_m is not None and s.z_m > 5.0 for s in steps)

    # Link loss: the watchdog sees it while the overseer thinks; the sortie pauses.
    sim.drop_link(60.0)  # until restore_link below
    failsafe = ws.next("failsafe", timeout=10)
    assert failsafe["kind"] == "link_loss" and failsafe["response"] == "hold"
    ws.next("state", where=lambda m: m["state"] == "paused", timeout=5)

    def failsafe_kinds() -> list[str]:
        return [e.kind for e in stored(server, FailsafeEvent, sortie["id"])]

    # The pause is stored just after it is announced.
    wait_for(lambda: "pause" in failsafe_kinds(), 5.0, "the pause in the store")
    assert "link_loss" in failsafe_kinds()
    sim.restore_link()
    assert vehicle.telemetry.wait_for(lambda s: s.heartbeat_age_s() < 1.5, 5.0) is not None
    # The watchdog clears the condition on its next look, then publishes the telemetry:
    # the second report of a live link follows a look that saw the link alive.
    for _ in range(2):
        ws.next("telemetry", where=lambda m: m["link_alive"], timeout=5)
    assert post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/resume").status_code == 200
    proposal = ws.next("proposal", where=lambda m: m["t"] == 8, timeout=10)
    ws.send(type="decide", t=8, action=[1, 1, 0, 1])
    assert ws.next("step", where=lambda m: m["t"] == 8, timeout=20)["executed"] == [1, 1, 0, 1]

    r = post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/stop")
    assert r.json()["state"] == "ended"
    assert not sim.armed and sim.pose.z_m == 0.0  # landed on the way out
    with server.state.store.sessions() as s:
        assert s.scalar(select(Vehicle.kind).where(Vehicle.name == "mavlink-sim")) == "mavlink-sim"
        config = s.scalar(select(Sortie.config).where(Sortie.id == sortie["id"]))
        assert config is not None and config["segmenter"]["name"] == "ground-truth"


def test_take_off_waits_for_gps_and_landing_grounds_the_sortie_until_the_next_take_off(
    server, tokens, open_socket
):
    r = create(server, tokens.overseer, mode="gate")
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    flight = server.state.manager.flight(sid)
    sim = flight.link.sim
    ws = open_socket(sid, tokens.overseer)
    ws.next("hello")
    # The watchdog streams the telemetry from the start, on the ground.
    tel = ws.next("telemetry", timeout=5)
    assert tel["armed"] is False and tel["airborne"] is False and tel["gps_fix"] == "3d"
    assert tel["satellites"] == 14 and tel["min_satellites"] == 9 and tel["preflight"] == []

    sim.lose_gps()
    with server.client(tokens.overseer) as c:
        wait_for(lambda: c.get(f"/api/sorties/{sid}/vehicle").json()["preflight"], 5, "GPS lost")
    refused = post(server, tokens.overseer, f"/api/sorties/{sid}/takeoff")
    assert refused.status_code == 409
    assert "no 3-D GPS fix" in refused.json()["detail"]
    assert "satellites < 9 required" in refused.json()["detail"]
    assert not sim.armed and sim.pose.z_m == 0.0
    sim.lose_gps(False)
    with server.client(tokens.overseer) as c:
        wait_for(
            lambda: c.get(f"/api/sorties/{sid}/vehicle").json()["preflight"] == [], 5, "GPS back"
        )
    # An admin may take off a sortie somebody else controls.
    r = post(server, tokens.admin, f"/api/sorties/{sid}/takeoff")
    assert r.status_code == 200, r.text
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/start").status_code == 200
    ws.next("proposal", where=lambda m: m["t"] == 0, timeout=10)
    ws.send(type="decide", t=0, action=None)
    ws.next("step", where=lambda m: m["t"] == 0, timeout=20)

    landed = post(server, tokens.overseer, f"/api/sorties/{sid}/land")
    assert landed.status_code == 200, landed.text
    ws.next("state", where=lambda m: m["state"] == "paused", timeout=5)
    # The loop's hold for the pause (it may come after the land command) keeps descending.
    flight.link.vehicle.hold("paused")
    assert flight.link.vehicle.wait_landed(30.0)
    modes = [(e.detail["mode"], round(e.received_at, 2)) for e in sim.events("mode")]
    assert modes[-1][0] == "LAND", (
        modes,
        [(c.detail["name"], round(c.received_at, 2)) for c in sim.events("command")],
    )
    assert not sim.armed and sim.pose.z_m == 0.0
    grounded = post(server, tokens.overseer, f"/api/sorties/{sid}/resume")
    assert grounded.status_code == 409 and "take off first" in grounded.json()["detail"]
    twice = post(server, tokens.overseer, f"/api/sorties/{sid}/land")
    assert twice.status_code == 409 and "nothing to land" in twice.json()["detail"]

    # A second take-off continues the same sortie; an e-stop stops its landing mid-air
    # (it hovers, nothing flies), and Land then lands it.
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/takeoff").status_code == 200
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/resume").status_code == 200
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/land").status_code == 200
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/estop").status_code == 200
    hovering = flight.link.vehicle.telemetry.wait_for(
        lambda s: s.flight_mode == "HOLD" and s.in_air, 10.0
    )
    assert hovering is not None and sim.pose.z_m > 0.5
    stuck = post(server, tokens.overseer, f"/api/sorties/{sid}/resume")
    assert stuck.status_code == 409 and "hovering after an e-stop" in stuck.json()["detail"]
    up = post(server, tokens.overseer, f"/api/sorties/{sid}/takeoff")
    assert up.status_code == 409 and "land it" in up.json()["detail"]
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/land").status_code == 200
    assert flight.link.vehicle.wait_landed(30.0) and sim.pose.z_m == 0.0
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/takeoff").status_code == 200
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/resume").status_code == 200
    ws.next("proposal", where=lambda m: m["t"] == 1, timeout=10)
    ws.send(type="decide", t=1, action=None)
    ws.next("step", where=lambda m: m["t"] == 1, timeout=20)
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/stop").json()["state"] == "ended"
    names = [e.detail["name"] for e in sim.events("command") if e.detail["result"] == 0]
    assert names.count("takeoff") == 3 and names.count("land") == 4  # 3 asked, 1 at stop
    kinds = [e.kind for e in stored(server, FailsafeEvent, sid)]
    assert kinds.count("takeoff") == 3 and "takeoff_refused" in kinds and kinds.count("land") == 3
    assert len(stored(server, Step, sid)) == 2


def test_the_built_in_simulator_needs_no_take_off(tmp_path):
    with live_server(tmp_path, admin_password=ADMIN_PASSWORD) as sim_server:
        token = sim_server.login("admin", ADMIN_PASSWORD)
        r = post(sim_server, token, "/api/sorties", preset="easy", river_seed=1, ic_seed=1)
        sid = r.json()["id"]
        refused = post(sim_server, token, f"/api/sorties/{sid}/takeoff")
        assert refused.status_code == 409 and "built-in simulator" in refused.json()["detail"]
        assert post(sim_server, token, f"/api/sorties/{sid}/start").status_code == 200
        assert post(sim_server, token, f"/api/sorties/{sid}/stop").status_code == 200
