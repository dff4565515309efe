"""Settings of a MAVLink vehicle link (step sizes, pre-flight limits, tolerances, timeouts)
and of the MAVLink vehicle simulator (``SimSettings``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from core.actions import ActionSwitches
from core.sim.kinematics import StepSizes
from core.vehicle.geo import GeoOrigin

# The paper's field increments (real drone): 5 m vertical, 15 deg, 10 m forward, 5 m lateral.
FIELD_STEP_SIZES = StepSizes(vertical_m=5.0, yaw_deg=15.0, longitudinal_m=10.0, lateral_m=5.0)


class VehicleConfigError(ValueError):
    """A vehicle setting out of range."""


@dataclass(frozen=True)
class VehicleConfig:
    """How actions become setpoints and when the vehicle refuses to move."""

    step_sizes: StepSizes = FIELD_STEP_SIZES
    switches: ActionSwitches = field(default_factory=ActionSwitches)
    min_satellites: int = 9  # the authors' drone refused below 9
    takeoff_altitude_m: float = 10.0
    connect_timeout_s: float = 10.0
    reach_timeout_s: float = 20.0  # one step's setpoint must be reached within this
    position_tolerance_m: float = 0.5
    yaw_tolerance_deg: float = 3.0
    link_timeout_s: float = 3.0  # no heartbeat this long = link lost

    def __post_init__(self) -> None:
        for name in ("vertical_m", "yaw_deg", "longitudinal_m", "lateral_m"):
            _positive(f"step_sizes.{name}", getattr(self.step_sizes, name))
        for name in (
            "takeoff_altitude_m",
            "connect_timeout_s",
            "reach_timeout_s",
            "position_tolerance_m",
            "yaw_tolerance_deg",
            "link_timeout_s",
        ):
            _positive(name, getattr(self, name))
        if isinstance(self.min_satellites, bool) or not isinstance(self.min_satellites, int):
            raise VehicleConfigError(
                f"min_satellites must be an integer, got {self.min_satellites!r}"
            )
        if not 0 <= self.min_satellites <= 64:
            raise VehicleConfigError(
                f"min_satellites must be in [0, 64], got {self.min_satellites}"
            )


def _positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise VehicleConfigError(f"{name} must be a number, got {value!r}")
    if value <= 0:
        raise VehicleConfigError(f"{name} must be positive, got {value}")


@dataclass
class SimSettings:
    """How the simulated vehicle flies and talks."""

    preset: str = "medium"
    river_seed: int = 0
    ic_seed: int = 0
    origin: GeoOrigin = field(default_factory=lambda: GeoOrigin(47.3977, 8.5456, 488.0))
    max_speed_m_s: float = 12.0  # horizontal
    max_climb_m_s: float = 4.0
    max_yaw_rate_deg_s: float = 90.0
    takeoff_altitude_m: float = 8.0
    heartbeat_hz: float = 1.0  # PX4 sends 1 Hz
    telemetry_hz: float = 30.0  # position, attitude
    status_hz: float = 4.0  # battery, GPS, landed state
    tick_hz: float = 100.0  # physics
    battery_drain_pct_per_min: float = 2.0
    satellites: int = 14
    display_size: tuple[int, int] = (640, 480)
