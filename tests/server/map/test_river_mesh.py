"""Triangles and segments: shapes viser accepts, faces up, fences standing on the line."""

from __future__ import annotations

import numpy as np
import pytest

from server.map.river_mesh import (
    dashed_segments,
    polygon_mesh,
    polyline_segments,
    posts,
    ribbon_mesh,
    wall_mesh,
)


def _face_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (verts[faces[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def test_ribbon_covers_the_strip_facing_up() -> None:
    x = np.arange(5.0)
    left = np.stack([x, np.full(5, 2.0)], axis=1)
    right = np.stack([x, np.full(5, -2.0)], axis=1)
    verts, faces = ribbon_mesh(left, right, z_m=0.5)
    assert verts.shape == (10, 3) and faces.shape == (8, 3)
    assert faces.max() == 9 and (verts[:, 2] == 0.5).all()
    normals = _face_normals(verts, faces)
    assert (normals[:, 2] > 0).all()
    # Two triangles per quad of 1 m x 4 m: the whole strip's area, no overlap.
    assert np.abs(normals[:, 2]).sum() / 2 == pytest.approx(4 * 4.0)
    with pytest.raises(ValueError, match="same length"):
        ribbon_mesh(left, right[:-1])


def test_wall_and_fence_stand_between_the_heights() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    verts, faces = wall_mesh(line, 1.0, 20.0)
    assert set(verts[:, 2]) == {1.0, 20.0} and faces.shape == (4, 3)
    assert np.abs(_face_normals(verts, faces)[:, 1]).sum() / 2 == pytest.approx(20 * 19.0)
    fence = posts(line, 1.0, 20.0, spacing=2)
    assert fence.shape == (2, 2, 3)
    np.testing.assert_allclose(fence[:, 0, :2], line[[0, 2]])
    np.testing.assert_allclose(fence[:, :, 2], [[1.0, 20.0], [1.0, 20.0]])


def test_segments_join_consecutive_points() -> None:
    line = np.array([[float(i), 0.0] for i in range(9)])
    segs = polyline_segments(line, 0.1)
    assert segs.shape == (8, 2, 3) and segs.dtype == np.float32
    np.testing.assert_allclose(segs[:, 1, :2], segs[:, 0, :2] + [1.0, 0.0])
    dashes = dashed_segments(line, 0.1, every=2)
    np.testing.assert_allclose(dashes[:, 0, 0], [0, 1, 4, 5])


def test_a_concave_polygon_is_filled_exactly() -> None:
    ring = np.array(
        [[0.0, 0.0], [100.0, 0.0], [100.0, 200.0], [80.0, 200.0], [80.0, 20.0], [20.0, 20.0],
         [20.0, 200.0], [0.0, 200.0]]
    )  # fmt: skip
    verts, faces = polygon_mesh(ring, z_m=0.0)
    normals = _face_normals(verts, faces)
    assert (normals[:, 2] > 0).all()
    # The U's area (100 x 200 minus the 60 x 180 gap), nothing of the gap filled.
    assert np.abs(normals[:, 2]).sum() / 2 == pytest.approx(100 * 200 - 60 * 180, rel=1e-6)
