"""Body-frame waypoint kinematics: an executed action moves the drone by fixed increments."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from core.actions import Action


class Pose(NamedTuple):
    """Drone pose in the world frame: metres and a heading counter-clockwise from +x."""

    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class StepSizes:
    """Increment per non-no-op branch index (the simulator's, not the field's)."""

    vertical_m: float = 1.0
    yaw_deg: float = 15.0
    longitudinal_m: float = 1.0
    lateral_m: float = 0.5


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def apply_action(pose: Pose, executed: Action, sizes: StepSizes) -> Pose:
    """Pose after ``executed`` (already filtered by the action switches).

    Index 0 is up / left / forward / left and 2 is down / right / back / right. Without
    first-branch-wins several branches act in one step: translations use the heading
    at the start of the step, then the yaw turns.
    """
    vertical, yaw_i, longitudinal, lateral = executed
    # Index 0 -> +1, 1 -> 0, 2 -> -1 for up, left-turn, forward and left.
    sign = (1.0, 0.0, -1.0)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    fwd = sign[longitudinal] * sizes.longitudinal_m
    left = sign[lateral] * sizes.lateral_m
    x = pose.x + fwd * c - left * s
    y = pose.y + fwd * s + left * c
    z = pose.z + sign[vertical] * sizes.vertical_m
    yaw = wrap_angle(pose.yaw + sign[yaw_i] * math.radians(sizes.yaw_deg))
    return Pose(x, y, z, yaw)
