"""MAVSDK over real MAVLink (loopback UDP) against the vehicle simulator."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest

from core.actions import NOOP, effective_action
from core.model.novice import load_novice
from core.runner import Decision, DecisionOrigin, GroundTruthSegmenter, PolicySlot, Stepped
from core.runner.rigs import Rig
from core.sim.kinematics import Pose, apply_action
from core.vehicle import (
    MavsdkVehicle,
    PreflightError,
    SimCamera,
    VehicleConfig,
    VehicleLinkError,
)
from tests.core.vehicle.conftest import CONFIG, FAST, airborne, link, next_port
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(60)

OVERRIDES = {3: (1, 1, 0, 1), 7: (1, 0, 1, 1), 12: (1, 1, 1, 0), 16: (1, 2, 1, 1)}


class ScriptedOverseer:
    """Approves every proposal except on a few steps, where it overrides; remembers all."""

    def __init__(self) -> None:
        self.decisions: dict[int, Decision] = {}

    def decide(self, request):
        override = OVERRIDES.get(request.t)
        d = Decision(origin=DecisionOrigin.HUMAN, human_action=override, decided_by=1)
        self.decisions[request.t] = d
        return d


class Sink:
    def __init__(self, sim) -> None:
        self.sim = sim
        self.steps: list = []
        self.setpoints_at_record: list[int] = []

    def record(self, step) -> None:
        # Durable before the command: the simulator has not seen this step's setpoint yet.
        self.setpoints_at_record.append(len(self.sim.events("setpoint")))
        self.steps.append(step)


def test_a_sortie_of_20_steps_flies_through_the_step_loop_and_every_setpoint_matches_a_decision():
    with link() as (sim, vehicle):
        start = vehicle.arm_and_takeoff(6.0)
        assert abs(sim.pose.z_m - 6.0) <= CONFIG.position_tolerance_m
        decider, sink = ScriptedOverseer(), Sink(sim)
        rig = Rig(SimCamera(sim, vehicle), vehicle, GroundTruthSegmenter(), decider)
        loop = rig.loop(PolicySlot(load_novice().net, checkpoint_id=1), sink=sink, seed=3)
        loop.start()
        offboard_setpoints = len(sim.events("setpoint"))
        results: list = [loop.step() for _ in range(20)]
        assert all(isinstance(r, Stepped) for r in results)
        assert all(r.execution.info["reached"] for r in results)

        # Chain the executed actions through the kinematics from the hover pose: the
        # simulator must have received exactly those waypoints, in order.
        sizes = vehicle.config.step_sizes
        pose = Pose(start.x_m, start.y_m, start.z_m, start.yaw_rad)
        expected = []
        for t, r in enumerate(results):
            d = decider.decisions[t]
            executed = d.executed(r.step.proposal)
            assert r.step.executed == executed
            assert (r.step.decision.human_action is not None) == (t in OVERRIDES)
            new = apply_action(pose, effective_action(executed, vehicle.config.switches), sizes)
            if new != pose:
                expected.append(new)
            pose = new
        seen = sim.events("setpoint")[offboard_setpoints:]
        assert len(seen) == len(expected)
        for got, want in zip(seen, expected, strict=True):
            got_pose = got.detail
            assert math.isclose(got_pose["x"], want.x, abs_tol=1e-3)
            assert math.isclose(got_pose["y"], want.y, abs_tol=1e-3)
            assert math.isclose(got_pose["z"], want.z, abs_tol=1e-3)
            assert math.isclose(
                math.remainder(got_pose["yaw"] - want.yaw, 2 * math.pi), 0.0, abs_tol=1e-3
            )
        # Each step was recorded before its setpoint reached the vehicle.
        assert sink.setpoints_at_record == sorted(sink.setpoints_at_record)
        assert len(sink.steps) == 20
        # The frames show the simulator's pose, and carry the link's telemetry.
        final = loop._frame
        assert final is not None and final.pose is not None
        assert math.isclose(final.pose.x_m, sim.pose.x_m, abs_tol=0.6)
        assert final.telemetry["gps_fix"] == "3d" and final.telemetry["armed"] is True

        vehicle.land()
        assert vehicle.wait_landed(10.0)
        assert sim.pose.z_m == 0.0 and not sim.armed
    modes = [e.detail["mode"] for e in sim.events("mode")]
    assert modes[0] == "OFFBOARD" and modes[-1] == "LAND"
    commands = [e.detail["name"] for e in sim.events("command")]
    assert commands[:2] == ["arm", "takeoff"]


def test_telemetry_reports_position_attitude_battery_gps_mode_and_link():
    with airborne() as (sim, vehicle):
        # A heartbeat and a status round after the mode change.
        snap = vehicle.telemetry.wait_for(
            lambda s: (
                s.flight_mode == "OFFBOARD"
                and s.armed
                and s.in_air
                and s.gps_reported
                and math.isfinite(s.battery_pct)
            ),
            5.0,
        )
        assert snap is not None
        d = snap.as_dict()
        assert d["gps_fix"] == "3d" and d["satellites"] == FAST.satellites
        assert d["armed"] and d["in_air"] and d["flight_mode"] == "OFFBOARD"
        assert 0 < d["battery_pct"] <= 100 and d["battery_v"] > 10
        assert math.isclose(d["pose"]["z"], 8.0, abs_tol=0.5)
        assert math.isclose(d["rel_alt_m"], sim.pose.z_m, abs_tol=0.5)
        lat, lon = FAST.origin.to_geodetic(sim.pose.x_m, sim.pose.y_m)
        assert math.isclose(d["lat_deg"], lat, abs_tol=1e-5) and math.isclose(
            d["lon_deg"], lon, abs_tol=1e-5
        )
        assert math.isclose(
            d["yaw_deg"] % 360, (90 - math.degrees(sim.pose.yaw_rad)) % 360, abs_tol=1.0
        )
        assert d["heartbeat_age_s"] < CONFIG.link_timeout_s and vehicle.link_alive()


def test_connecting_to_nothing_fails_by_the_deadline_with_a_clear_error():
    started = time.monotonic()
    with pytest.raises(VehicleLinkError, match=r"no autopilot answered .* within 0\.5 s"):
        MavsdkVehicle.connect(
            f"udpin://127.0.0.1:{next_port()}", replace(CONFIG, connect_timeout_s=0.5)
        )
    assert time.monotonic() - started < 3.0


@pytest.mark.parametrize("url", ["http://127.0.0.1:1", "127.0.0.1:14540", "", "udpin:/x"])
def test_an_unsupported_url_is_refused(url):
    with pytest.raises(VehicleLinkError, match="unsupported vehicle URL"):
        MavsdkVehicle.connect(url, CONFIG)


def test_no_takeoff_without_a_3d_fix():
    with link() as (sim, vehicle):
        sim.lose_gps()
        assert vehicle.telemetry.wait_for(lambda s: s.gps_fix < 3, 2.0) is not None
        with pytest.raises(PreflightError, match="no 3-D GPS fix"):
            vehicle.arm_and_takeoff()
        assert not sim.armed and sim.events("command") == []


def test_no_takeoff_below_the_minimum_satellite_count():
    with link(replace(FAST, satellites=7)) as (sim, vehicle):
        with pytest.raises(PreflightError, match="7 satellites < 9 required"):
            vehicle.arm_and_takeoff()
        assert not sim.armed
    with link(replace(FAST, satellites=7), replace(CONFIG, min_satellites=6)) as (sim, vehicle):
        vehicle.arm_and_takeoff(3.0)
        assert sim.armed


def test_no_movement_without_gps_in_flight():
    with airborne() as (sim, vehicle):
        sim.lose_gps()
        assert vehicle.telemetry.wait_for(lambda s: s.gps_fix < 3, 2.0) is not None
        before, pose = len(sim.events("setpoint")), sim.pose
        execution = vehicle.execute((1, 1, 0, 1))
        assert "no 3-D GPS fix" in execution.info["refused"]
        assert len(sim.events("setpoint")) == before and sim.pose == pose
        assert vehicle.events[-1].kind == "no_gps"


def test_hold_land_and_rtl_are_answered_by_the_simulator():
    with airborne() as (sim, vehicle):
        vehicle.execute((1, 1, 0, 1))
        vehicle.hold("test")
        assert sim.mode == "HOLD"
        away = sim.pose
        vehicle.return_to_launch()
        assert sim.mode == "RETURN_TO_LAUNCH"
        assert vehicle.wait_landed(10.0)
        assert math.hypot(sim.pose.x_m - sim.home.x, sim.pose.y_m - sim.home.y) < 0.1
        assert math.hypot(away.x_m - sim.home.x, away.y_m - sim.home.y) > 5
    # A stepped vehicle after a hold re-enters offboard by itself.
    with airborne() as (sim, vehicle):
        vehicle.hold("pause")
        result = vehicle.execute((1, 1, 0, 1))
        assert result.info["reached"] and sim.mode == "OFFBOARD"


def test_noop_and_blocked_backward_send_no_motion():
    with airborne() as (sim, vehicle):
        before = len(sim.events("setpoint"))
        here = sim.pose
        for action in (NOOP, (1, 1, 2, 1)):  # back is blocked by the default switches
            assert vehicle.execute(action).info["reached"]
        assert sim.events("setpoint")[before:] == []
        assert math.dist((here.x_m, here.y_m), (sim.pose.x_m, sim.pose.y_m)) < 0.01


def test_field_step_sizes_are_the_papers_defaults():
    c = VehicleConfig()
    assert (
        c.step_sizes.longitudinal_m,
        c.step_sizes.lateral_m,
        c.step_sizes.vertical_m,
        c.step_sizes.yaw_deg,
    ) == (
        10.0,
        5.0,
        5.0,
        15.0,
    )
    assert c.min_satellites == 9


def test_the_simulator_runs_as_its_own_process_and_stops_on_sigterm():
    import signal
    import subprocess
    import sys

    port = next_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "core.vehicle",
            "--url",
            f"udpout:127.0.0.1:{port}",
            "--preset",
            "easy",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        vehicle = MavsdkVehicle.connect(
            f"udpin://127.0.0.1:{port}", replace(CONFIG, connect_timeout_s=20.0)
        )
        try:
            assert vehicle.telemetry.get().gps_fix == 3
            assert proc.stdin is not None and proc.stdout is not None
            assert "vehicle simulator on" in proc.stdout.readline()
            proc.stdin.write("lose-gps\n")
            proc.stdin.flush()
            assert proc.stdout.readline().startswith("ok lose-gps")
            assert vehicle.telemetry.wait_for(lambda s: s.gps_fix < 3, 3.0) is not None
            proc.stdin.write("explode\n")
            proc.stdin.flush()
            assert "unknown fault 'explode'" in proc.stdout.readline()
        finally:
            vehicle.close()
        proc.send_signal(signal.SIGTERM)  # interrupts the blocking read of stdin
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_hold_mid_step_ends_the_wait_without_a_failure():
    import threading

    slow = replace(FAST, max_speed_m_s=1.0)
    with airborne(settings=slow, config=replace(CONFIG, reach_timeout_s=10.0), altitude_m=3.0) as (
        sim,
        vehicle,
    ):
        result: dict = {}
        worker = threading.Thread(target=lambda: result.update(e=vehicle.execute((1, 1, 0, 1))))
        started = time.monotonic()
        before = len(sim.events("setpoint"))
        worker.start()
        # Mid-step: the step's setpoint reached the (slow) vehicle, which is now flying it.
        wait_for(lambda: len(sim.events("setpoint")) > before, 5.0, "the step's setpoint")
        vehicle.hold("e-stop")
        worker.join(timeout=5.0)
        assert time.monotonic() - started < 3.0
        assert result["e"].info["held"] and not result["e"].info["reached"]
        assert vehicle.events == [] and sim.mode == "HOLD"


def test_the_link_also_runs_over_tcp():
    from core.vehicle import MavlinkVehicleSim

    port = next_port()
    sim = MavlinkVehicleSim(f"tcpin:127.0.0.1:{port}", FAST).start()
    try:
        with MavsdkVehicle.connect(f"tcpout://127.0.0.1:{port}", CONFIG) as vehicle:
            vehicle.arm_and_takeoff(3.0)
            assert vehicle.execute((1, 1, 0, 1)).info["reached"]
            assert [e.detail["name"] for e in sim.events("command")][:2] == ["arm", "takeoff"]
    finally:
        sim.stop()
