"""Rotations between the frames the map uses, as viser's (w, x, y, z) quaternions.

- world: the site's local frame, x east, y north, z up; yaw counter-clockwise from +x.
- body (FLU): x forward (nose), y left, z up; ``body_wxyz_in_world(yaw)``.
- camera (OpenCV, viser's frustum): +z forward, +x right, +y down, pitched ``pitch``
  below the nose and never rolled; ``camera_wxyz_in_body(pitch)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import viser.transforms as vtf

from core.runner.types import VehiclePose
from core.sim.kinematics import Pose


class MapPose(NamedTuple):
    """A drone pose in the world frame: metres, and yaw in radians counter-clockwise from +x."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


def as_map_pose(pose: MapPose | VehiclePose | Pose | tuple[float, float, float, float]) -> MapPose:
    """The runner's ``VehiclePose``, the simulator's ``Pose`` or an (x, y, z, yaw) tuple.

    Raises ``ValueError`` for anything that is not four finite numbers.
    """
    values: tuple[float, ...]
    if isinstance(pose, VehiclePose):
        values = (pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad)
    else:
        values = tuple(pose)
    if len(values) != 4:
        raise ValueError(f"a pose is (x, y, z, yaw), got {pose!r}")
    out = MapPose(*(float(v) for v in values))
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"pose has a non-finite value: {pose!r}")
    return out


def body_wxyz_in_world(yaw_rad: float) -> np.ndarray:
    """Body (FLU) to world: a turn of ``yaw_rad`` about +z."""
    half = yaw_rad / 2
    return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])


def camera_wxyz_in_body(pitch_rad: float) -> np.ndarray:
    """OpenCV camera axes to body (FLU) axes, the camera looking ``pitch_rad`` down."""
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    # Columns: the camera's x (right), y (down), z (forward) written in body axes.
    rot = np.array(
        [
            [0.0, -s, c],
            [-1.0, 0.0, 0.0],
            [0.0, -c, -s],
        ]
    )
    return np.asarray(vtf.SO3.from_matrix(rot).wxyz, dtype=np.float64)


def vertical_fov_rad(horizontal_fov_deg: float, aspect: float) -> float:
    """Vertical field of view of a pinhole camera with this horizontal FOV and width/height."""
    return 2.0 * math.atan(math.tan(math.radians(horizontal_fov_deg) / 2) / aspect)
