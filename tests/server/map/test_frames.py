"""Frame conventions: yaw counter-clockwise from +x, the camera 15 deg below the nose."""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser.transforms as vtf

from core.runner.types import VehiclePose
from core.sim.kinematics import Pose
from server.map.frames import (
    MapPose,
    as_map_pose,
    body_wxyz_in_world,
    camera_wxyz_in_body,
    vertical_fov_rad,
)


def test_body_nose_points_along_the_yaw() -> None:
    yaw = math.radians(30)
    rot = vtf.SO3(body_wxyz_in_world(yaw)).as_matrix()
    np.testing.assert_allclose(rot @ [1, 0, 0], [math.cos(yaw), math.sin(yaw), 0], atol=1e-12)
    np.testing.assert_allclose(rot @ [0, 0, 1], [0, 0, 1], atol=1e-12)


def test_camera_looks_forward_and_down_without_roll() -> None:
    rot = vtf.SO3(camera_wxyz_in_body(math.radians(15))).as_matrix()
    forward = rot @ [0, 0, 1]  # OpenCV +z, in body FLU
    assert math.degrees(math.atan2(-forward[2], forward[0])) == pytest.approx(15.0)
    assert forward[1] == pytest.approx(0.0)
    np.testing.assert_allclose(rot @ [1, 0, 0], [0, -1, 0], atol=1e-12)  # image right = body right
    assert (rot @ [0, 1, 0])[2] < 0  # image down points below the horizon
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_vertical_fov_of_the_sim_camera() -> None:
    assert math.degrees(vertical_fov_rad(90.0, 640 / 480)) == pytest.approx(73.7397953, abs=1e-6)


def test_poses_of_every_kind() -> None:
    want = MapPose(1.0, 2.0, 3.0, 0.5)
    assert as_map_pose(VehiclePose(1.0, 2.0, 3.0, 0.5)) == want
    assert as_map_pose(Pose(1.0, 2.0, 3.0, 0.5)) == want
    assert as_map_pose((1, 2, 3, 0.5)) == want
    with pytest.raises(ValueError, match="non-finite"):
        as_map_pose((1.0, 2.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="x, y, z, yaw"):
        as_map_pose((1.0, 2.0, 3.0))  # type: ignore[arg-type]
