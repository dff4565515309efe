"""A sortie flown over real MAVLink from the console: `spar serve --vehicle mavlink-sim`.

The server starts the MAVLink vehicle simulator in process (loopback UDP on a port of the
drone's reserved range), connects through MAVSDK, takes off, and flies the gate's
decisions as offboard setpoints; failsafes pause the sortie and are stored.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from sqlalchemy import select

from core.actions import effective_action
from core.sim.kinematics import Pose, apply_action
from server.embedded import LiveServer, live_server
from storage.models import FailsafeEvent, Sortie, Step, Vehicle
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
    flight = server.state.manager.flight(sortie["id"])
    assert flight is not None and flight.link.sim is not None
    sim, vehicle = flight.link.sim, flight.link.vehicle
    assert sim.armed and sim.pose.z_m > 7.0  # took off after the pre-flight checks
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
    deadline = time.monotonic() + 5.0  # the pause is stored just after it is announced
    while time.monotonic() < deadline:
        kinds = [e.kind for e in stored(server, FailsafeEvent, sortie["id"])]
        if "pause" in kinds:
            break
        time.sleep(0.05)
    assert "link_loss" in kinds and "pause" in kinds
    sim.restore_link()
    assert vehicle.telemetry.wait_for(lambda s: s.heartbeat_age_s() < 1.5, 5.0) is not None
    time.sleep(0.3)  # the watchdog clears the condition on its next look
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
