"""Each failsafe tripped over real MAVLink against the vehicle simulator, and the fences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core.queries import QueryAnswer, QueryAsk, QueryResult
from core.runner import Decision, DecisionOrigin, Hold, Proposal, VehiclePose
from core.sim import RiverEnv
from core.sim.kinematics import StepSizes
from core.vehicle import (
    FailsafeConfig,
    FailsafeGuard,
    FailsafeKind,
    PolygonFence,
    RiverCorridorFence,
)
from tests.core.vehicle.conftest import CONFIG, FAST, airborne
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(60)


class Approve:
    """Approves the proposal, or overrides with ``action``; counts questions."""

    def __init__(self, action=None) -> None:
        self.action = action
        self.asked = 0

    def decide(self, request):
        self.asked += 1
        return Decision(origin=DecisionOrigin.HUMAN, human_action=self.action)


class Request:
    def __init__(self, t: int, action=(1, 1, 0, 1)) -> None:
        self.t = t
        self.obs = np.zeros(256, np.uint8)
        self.proposal = Proposal(action, 0.0, np.full((4, 3), 1 / 3), 0.0, 1)
        self.history: list = []


def guard_for(vehicle, inner=None, fence=None, **config):
    events: list = []
    guard = FailsafeGuard(
        inner or Approve(),
        vehicle,
        fence=fence,
        config=FailsafeConfig(**{"link_timeout_s": CONFIG.link_timeout_s, **config}),
        on_event=events.append,
    )
    vehicle.on_event = guard.notify
    return guard, events


def river_fence():
    env = RiverEnv(preset=FAST.preset, river_seed=FAST.river_seed)
    return RiverCorridorFence(env.river, altitude_band_m=env.config.altitude_band_m)


def test_a_command_outside_the_corridor_is_refused_before_it_is_sent():
    wide = replace(
        CONFIG,
        step_sizes=StepSizes(vertical_m=30.0, yaw_deg=15.0, longitudinal_m=1.0, lateral_m=60.0),
    )
    with airborne(config=wide) as (sim, vehicle):
        override = Approve(action=(1, 1, 1, 0))  # 60 m to the left: off the river
        guard, events = guard_for(vehicle, override, fence=river_fence())
        before = len(sim.events("setpoint"))
        held = guard.decide(Request(0))
        assert isinstance(held, Hold) and held.reason.startswith("geofence: override")
        assert "off the centre line" in held.reason
        # The policy's own proposal is fenced the same way.
        guard.inner = Approve()
        held = guard.decide(Request(0, action=(0, 1, 1, 1)))  # 30 m up: above the band
        assert isinstance(held, Hold) and "policy" in held.reason and "altitude" in held.reason
        assert [e.kind for e in events] == [FailsafeKind.GEOFENCE] * 2
        assert events[0].detail["source"] == "override" and events[0].response == "refuse"
        assert events[0].record()["kind"] == "geofence"
        # Nothing reached the vehicle; an action inside the corridor passes.
        assert len(sim.events("setpoint")) == before
        assert isinstance(guard.decide(Request(0, action=(1, 1, 0, 1))), Decision)


def test_link_loss_holds_pauses_once_and_recovers():
    with airborne() as (sim, vehicle):
        guard, events = guard_for(vehicle)
        assert guard.check(0) is None
        sim.drop_link(60.0)  # until restore_link: holding blocks while its command times out
        wait_for(lambda: not vehicle.link_alive(), 10.0, "the vehicle to see the link lost")
        inner = guard.inner
        held = guard.decide(Request(0))
        assert isinstance(held, Hold) and held.reason.startswith("link lost")
        assert inner.asked == 0  # nothing is proposed to the overseer while the link is down
        assert isinstance(guard.decide(Request(0)), Hold)
        assert [e.kind for e in events] == [FailsafeKind.LINK_LOSS]  # once per outage
        assert events[0].pause and events[0].response == "hold"
        # The simulated PX4 stopped hearing setpoints and held by itself.
        assert sim.mode == "HOLD"
        sim.restore_link()
        assert vehicle.telemetry.wait_for(lambda s: s.heartbeat_age_s() < 0.3, 3.0) is not None
        assert isinstance(guard.decide(Request(0)), Decision)
        assert vehicle.execute((1, 1, 0, 1)).info["reached"]


def test_low_battery_returns_to_launch():
    with airborne() as (sim, vehicle):
        guard, events = guard_for(vehicle, low_battery_pct=30.0)
        sim.drain_battery(12.0)
        assert vehicle.telemetry.wait_for(lambda s: s.battery_pct < 30, 2.0) is not None
        held = guard.decide(Request(0))
        assert isinstance(held, Hold) and "returning to launch" in held.reason
        assert [e.kind for e in events] == [FailsafeKind.LOW_BATTERY]
        assert events[0].response == "rtl"
        assert sim.events("mode")[-1].detail["mode"] == "RETURN_TO_LAUNCH"
        assert isinstance(guard.decide(Request(1)), Hold)  # nothing more is sent
        assert vehicle.wait_landed(10.0)


def test_losing_gps_in_flight_holds():
    with airborne() as (sim, vehicle):
        guard, events = guard_for(vehicle)
        sim.lose_gps()
        assert vehicle.telemetry.wait_for(lambda s: s.gps_fix < 3, 2.0) is not None
        held = guard.decide(Request(0))
        assert isinstance(held, Hold) and "no 3-D GPS fix" in held.reason
        assert [e.kind for e in events] == [FailsafeKind.NO_GPS]
        assert sim.mode == "HOLD"


def test_a_timed_out_command_holds_and_alerts_until_resumed():
    slow = replace(FAST, max_speed_m_s=1.0)
    config = replace(CONFIG, reach_timeout_s=0.5)
    with airborne(settings=slow, config=config, altitude_m=3.0) as (sim, vehicle):
        guard, events = guard_for(vehicle)
        execution = vehicle.execute((1, 1, 0, 1))  # 10 m at 1 m/s: not in 0.5 s
        assert not execution.info["reached"] and "not reached" in execution.info["command_failed"]
        assert sim.mode == "HOLD"
        assert [e.kind for e in events] == [FailsafeKind.COMMAND_TIMEOUT]
        held = guard.decide(Request(1))
        assert isinstance(held, Hold) and held.reason.startswith("command failed")
        guard.resume()
        assert isinstance(guard.decide(Request(1)), Decision)


def test_a_rejected_command_holds_and_alerts():
    with airborne() as (sim, vehicle):
        guard, events = guard_for(vehicle)
        vehicle.hold("pause")
        sim.refuse("offboard")  # the next step must re-enter offboard: denied
        execution = vehicle.execute((1, 1, 0, 1))
        assert "offboard refused" in execution.info["command_failed"]
        assert [e.kind for e in events] == [FailsafeKind.COMMAND_REJECTED]
        assert isinstance(guard.decide(Request(1)), Hold)
        assert sim.mode == "HOLD"


def test_polygon_fence():
    square = np.array([[0, 0], [100, 0], [100, 50], [0, 50]], dtype=float)
    fence = PolygonFence(square, altitude_band_m=(2.0, 40.0))
    assert fence.check(VehiclePose(50, 25, 10, 0)) is None
    assert "outside the site's water polygon" in str(fence.check(VehiclePose(150, 25, 10, 0)))
    assert "altitude" in str(fence.check(VehiclePose(50, 25, 50, 0)))
    with pytest.raises(ValueError, match=">= 3"):
        PolygonFence(np.zeros((2, 2)))


def test_failsafe_config_is_validated():
    with pytest.raises(ValueError, match="link_timeout_s"):
        FailsafeConfig(link_timeout_s=0)
    with pytest.raises(ValueError, match="low_battery_pct"):
        FailsafeConfig(low_battery_pct=100)


class Demonstrate(Approve):
    """Answers every query with ``motion`` (a gate asked to demonstrate)."""

    def __init__(self, motion) -> None:
        super().__init__()
        self.motion = motion

    def demonstrate(self, request, ask):
        self.asked += 1
        result = QueryResult(ask, QueryAnswer.DEMONSTRATED, 1.0)
        return Decision(origin=DecisionOrigin.HUMAN, human_action=self.motion, query=result)


def test_a_demonstrated_motion_is_fenced_like_an_override_and_a_failsafe_holds_a_query():
    wide = replace(
        CONFIG,
        step_sizes=StepSizes(vertical_m=30.0, yaw_deg=15.0, longitudinal_m=1.0, lateral_m=60.0),
    )
    ask = QueryAsk(t=0, rule="Q1", score=0.5, probability=0.5)
    with airborne(config=wide) as (sim, vehicle):
        guard, events = guard_for(vehicle, Demonstrate((1, 1, 1, 0)), fence=river_fence())
        held = guard.demonstrate(Request(0), ask)  # 60 m to the left: off the river
        assert isinstance(held, Hold) and held.reason.startswith("geofence: demonstration")
        assert events[-1].detail["source"] == "demonstration"
        guard.inner = Demonstrate((1, 1, 0, 1))
        flown = guard.demonstrate(Request(0), ask)
        assert isinstance(flown, Decision) and flown.demonstrated
        sim.drop_link(60.0)
        wait_for(lambda: not vehicle.link_alive(), 10.0, "the vehicle to see the link lost")
        asked = guard.inner.asked
        assert isinstance(guard.demonstrate(Request(1), ask), Hold)
        assert guard.inner.asked == asked  # nobody is asked while the link is down
        sim.restore_link()
    guard.inner = Approve()
    with pytest.raises(TypeError, match="cannot be asked"):
        guard.demonstrate(Request(0), ask)
