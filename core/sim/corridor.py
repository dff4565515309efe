"""The flight corridor: a volume extruded from the river spline plus a yaw limit."""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.end_reasons import EndReason
from core.sim.kinematics import Pose, wrap_angle
from core.sim.river import River, RiverLocation


@dataclass(frozen=True)
class CorridorLimits:
    """Bounds a pose must respect; leaving them ends the episode."""

    altitude_band_m: tuple[float, float]
    yaw_limit_rad: float
    width_scale: float  # lateral limit = width_scale * local half width


def yaw_error(pose: Pose, where: RiverLocation) -> float:
    """Heading error to the local river tangent, in [-pi, pi)."""
    return wrap_angle(pose.yaw - where.heading_rad)


def corridor_violation(
    river: River, pose: Pose, limits: CorridorLimits
) -> tuple[EndReason | None, RiverLocation]:
    """The safety end reason a pose triggers (None if it is fine) and where it lies.

    Order when several apply: a bridge hit first (it is physical), then the altitude
    band, the lateral / along-river limits and finally the heading.
    """
    where = river.locate(pose.x, pose.y)
    if river.bridge_at(pose.x, pose.y, pose.z) is not None:
        return EndReason.COLLISION, where
    lo, hi = limits.altitude_band_m
    if not lo <= pose.z <= hi:
        return EndReason.OUT_OF_VOLUME_VERTICAL, where
    outside = (
        not where.inside_map
        or where.s_m < 0.0
        or where.s_m > river.length_m
        or abs(where.lateral_m) > limits.width_scale * where.half_width_m
    )
    if outside:
        return EndReason.OUT_OF_VOLUME_HORIZONTAL, where
    if abs(yaw_error(pose, where)) > limits.yaw_limit_rad + 1e-9:
        return EndReason.YAW_OVER_DEVIATION, where
    return None, where


def limits_from_degrees(
    altitude_band_m: tuple[float, float], yaw_limit_deg: float, width_scale: float
) -> CorridorLimits:
    """Build ``CorridorLimits`` from the config's units."""
    return CorridorLimits(
        altitude_band_m=(float(altitude_band_m[0]), float(altitude_band_m[1])),
        yaw_limit_rad=math.radians(yaw_limit_deg),
        width_scale=float(width_scale),
    )
