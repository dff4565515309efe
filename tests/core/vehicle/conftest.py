"""A MAVLink vehicle simulator and a MAVSDK vehicle talking over loopback UDP.

Ports come from the range reserved for these tests (55440-55479), one per test so that a
slow teardown never hands a test its neighbour's simulator.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import pytest

from core.vehicle import MavlinkVehicleSim, MavsdkVehicle, SimSettings, VehicleConfig

_PORTS = itertools.count(55440)

# Fast but physical: a 10 m step takes a quarter of a second.
FAST = SimSettings(
    preset="easy",
    river_seed=4,
    ic_seed=2,
    max_speed_m_s=40.0,
    max_climb_m_s=20.0,
    max_yaw_rate_deg_s=360.0,
    heartbeat_hz=5.0,
)
# The link timeout is 7 heartbeat periods: a loaded CI machine can starve the simulator
# for a few hundred milliseconds, and that must not read as a lost link.
CONFIG = VehicleConfig(connect_timeout_s=5.0, reach_timeout_s=3.0, link_timeout_s=1.4)


def next_port() -> int:
    port = next(_PORTS)
    if port > 55479:
        raise RuntimeError("out of reserved test ports (55440-55479)")
    return port


@contextmanager
def link(
    settings: SimSettings = FAST, config: VehicleConfig = CONFIG, **vehicle_kwargs
) -> Iterator[tuple[MavlinkVehicleSim, MavsdkVehicle]]:
    """A running simulator and a vehicle connected to it (on the ground)."""
    port = next_port()
    sim = MavlinkVehicleSim(f"udpout:127.0.0.1:{port}", settings).start()
    try:
        vehicle = MavsdkVehicle.connect(f"udpin://127.0.0.1:{port}", config, **vehicle_kwargs)
        try:
            yield sim, vehicle
        finally:
            vehicle.close()
    finally:
        sim.stop()
        assert sim.error is None, f"the simulator died: {sim.error!r}"


@contextmanager
def airborne(
    settings: SimSettings = FAST, config: VehicleConfig = CONFIG, altitude_m: float = 8.0, **kw
) -> Iterator[tuple[MavlinkVehicleSim, MavsdkVehicle]]:
    """As ``link``, taken off and hovering in offboard at ``altitude_m``."""
    with link(settings, config, **kw) as (sim, vehicle):
        vehicle.arm_and_takeoff(altitude_m)
        yield sim, vehicle


@pytest.fixture
def sim_settings() -> SimSettings:
    return replace(FAST)
