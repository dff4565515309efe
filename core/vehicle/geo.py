"""Frames of the vehicle link: local ENU (the loop's), NED (MAVLink's) and geodetic.

The loop's ``VehiclePose`` is local ENU: x east, y north, z up, yaw counter-clockwise
from east (the simulator's convention). MAVLink's local frame is NED with yaw clockwise
from north. Geodetic positions are projected on a local tangent plane at an origin
(equirectangular; exact to centimetres over the few kilometres a sortie spans).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.runner.types import VehiclePose
from core.sim.kinematics import wrap_angle

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius


@dataclass(frozen=True)
class NedTarget:
    """A local NED position setpoint and heading, as offboard control takes it."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float  # clockwise from north, in [-180, 180)


def enu_yaw_to_ned_deg(yaw_rad: float) -> float:
    """ENU yaw (rad, CCW from east) -> NED heading (deg, CW from north) in [-180, 180)."""
    return (90.0 - math.degrees(yaw_rad) + 180.0) % 360.0 - 180.0


def ned_deg_to_enu_yaw(yaw_deg: float) -> float:
    """NED heading (deg, CW from north) -> ENU yaw (rad, CCW from east) in [-pi, pi)."""
    return wrap_angle(math.radians(90.0 - yaw_deg))


def pose_to_ned(pose: VehiclePose) -> NedTarget:
    """The NED setpoint of an ENU pose."""
    return NedTarget(pose.y_m, pose.x_m, -pose.z_m, enu_yaw_to_ned_deg(pose.yaw_rad))


def ned_to_pose(north_m: float, east_m: float, down_m: float, yaw_deg: float) -> VehiclePose:
    """The ENU pose of a NED position and heading."""
    return VehiclePose(east_m, north_m, -down_m, ned_deg_to_enu_yaw(yaw_deg))


@dataclass(frozen=True)
class GeoOrigin:
    """The geodetic origin of a local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        check_lat_lon(self.lat_deg, self.lon_deg)

    def to_enu(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(east, north) metres of a geodetic position."""
        check_lat_lon(lat_deg, lon_deg)
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        east = math.radians(dlon) * EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))
        north = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        return east, north

    def to_geodetic(self, east_m: float, north_m: float) -> tuple[float, float]:
        """(lat, lon) degrees of a local (east, north) position."""
        lat = self.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        coslat = math.cos(math.radians(self.lat_deg))
        lon = self.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * coslat))
        return lat, (lon + 180.0) % 360.0 - 180.0


class CoordinateRangeError(ValueError):
    """A latitude or longitude outside its range (or not a number)."""


def check_lat_lon(lat_deg: float, lon_deg: float) -> None:
    """Refuse a latitude outside [-90, 90] (poles excluded) or a longitude outside [-180, 180]."""
    for name, v, lim in (("latitude", lat_deg, 90.0), ("longitude", lon_deg, 180.0)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise CoordinateRangeError(f"{name} must be a finite number, got {v!r}")
        if not -lim <= float(v) <= lim:
            raise CoordinateRangeError(f"{name} {v} is outside [-{lim:g}, {lim:g}]")
    if abs(float(lat_deg)) > 89.9:
        # The tangent plane degenerates at the poles; no river is flown there.
        raise CoordinateRangeError(f"latitude {lat_deg} is too close to a pole")
