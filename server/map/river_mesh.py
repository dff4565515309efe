"""Triangles and line segments for the map, built from ``RiverGeometry`` polylines.

All arrays are in the site's local world frame (x east, y north, z up, metres) and
shaped as viser wants them: vertices (V, 3) float32, faces (F, 3) uint32, segments
(S, 2, 3) float32.
"""

from __future__ import annotations

import itertools

import numpy as np
from matplotlib.path import Path
from matplotlib.tri import Triangulation


def ribbon_mesh(
    left: np.ndarray, right: np.ndarray, z_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A flat strip at height ``z_m`` joining sample i of ``left`` to sample i of ``right``.

    Returns (vertices (2N, 3), faces (2(N-1), 3)); the faces point up (+z) when ``left``
    lies to the left of the direction of travel.
    """
    n = len(left)
    if len(right) != n or n < 2:
        raise ValueError(f"a ribbon needs two edges of the same length >= 2, got {n}, {len(right)}")
    verts = np.empty((2 * n, 3), dtype=np.float32)
    verts[0::2, :2] = left
    verts[1::2, :2] = right
    verts[:, 2] = z_m
    i = np.arange(n - 1, dtype=np.uint32)
    left_i, right_i = 2 * i, 2 * i + 1
    # Counter-clockwise seen from above: right_i -> right_{i+1} -> left_{i+1} -> left_i.
    faces = np.concatenate(
        [
            np.stack([right_i, right_i + 2, left_i + 2], axis=1),
            np.stack([right_i, left_i + 2, left_i], axis=1),
        ]
    )
    return verts, faces


def inside_water(
    points: np.ndarray, centerline: np.ndarray, left: np.ndarray, right: np.ndarray
) -> np.ndarray:
    """(N,) bool: which of ``points`` (N, 2) lie on the water of a stretch given by its
    centre line and edges (within the local half width of the nearest centre sample)."""
    half = np.linalg.norm(left - right, axis=1) / 2  # (M,)
    d2 = ((points[:, None, :] - centerline[None, :, :]) ** 2).sum(axis=2)  # (N, M)
    nearest = d2.argmin(axis=1)
    return np.sqrt(d2[np.arange(len(points)), nearest]) < half[nearest]


def polygon_mesh(
    ring: np.ndarray, z_m: float = 0.0, max_edge_m: float = 5.0
) -> tuple[np.ndarray, np.ndarray]:
    """A flat, possibly concave polygon (a closed ring, (N, 2)) as triangles facing up.

    Delaunay triangles of the ring's points (edges split to ``max_edge_m`` first, so the
    triangulation follows the outline) whose centroids lie inside the polygon.
    """
    closed = np.vstack([ring, ring[:1]]) if not np.allclose(ring[0], ring[-1]) else ring
    pts = [closed[:1]]
    for a, b in itertools.pairwise(closed):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / max_edge_m)))
        pts.append(a + (b - a) * (np.arange(1, k + 1)[:, None] / k))
    dense = np.vstack(pts)[:-1]  # the last point repeats the first
    tri = Triangulation(dense[:, 0], dense[:, 1])
    faces = tri.triangles
    centroids = dense[faces].mean(axis=1)
    faces = faces[Path(closed).contains_points(centroids)]
    # Counter-clockwise seen from above: flip the triangles that are not.
    a, b, c = (dense[faces[:, k]] for k in range(3))
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    faces[cw] = faces[cw][:, ::-1]
    verts = np.empty((len(dense), 3), dtype=np.float32)
    verts[:, :2] = dense
    verts[:, 2] = z_m
    return verts, faces.astype(np.uint32)


def wall_mesh(line: np.ndarray, z_low_m: float, z_high_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A vertical curtain standing on the polyline ``line`` from ``z_low_m`` to ``z_high_m``."""
    n = len(line)
    verts = np.empty((2 * n, 3), dtype=np.float32)
    verts[0::2, :2] = line
    verts[1::2, :2] = line
    verts[0::2, 2] = z_low_m
    verts[1::2, 2] = z_high_m
    i = np.arange(n - 1, dtype=np.uint32)
    low, high = 2 * i, 2 * i + 1
    faces = np.concatenate(
        [np.stack([low, low + 2, high + 2], axis=1), np.stack([low, high + 2, high], axis=1)]
    )
    return verts, faces


def polyline_segments(line: np.ndarray, z_m: float = 0.0) -> np.ndarray:
    """Consecutive points of a (N, 2) polyline as (N-1, 2, 3) segments at height ``z_m``."""
    pts = np.empty((len(line), 3), dtype=np.float32)
    pts[:, :2] = line
    pts[:, 2] = z_m
    return np.stack([pts[:-1], pts[1:]], axis=1)


def segments_outside(segments: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The (S, 2, 3) ``segments`` of a polyline whose two ends are not ``inside`` ((S+1,))."""
    keep = ~(inside[:-1] | inside[1:])
    return segments[keep]


def dashed_segments(line: np.ndarray, z_m: float = 0.0, every: int = 2) -> np.ndarray:
    """Every other run of ``every`` segments of ``polyline_segments`` (a dashed line)."""
    segs = polyline_segments(line, z_m)
    keep = (np.arange(len(segs)) // max(1, every)) % 2 == 0
    return segs[keep]


def posts(line: np.ndarray, z_low_m: float, z_high_m: float, spacing: int) -> np.ndarray:
    """Vertical (K, 2, 3) segments at every ``spacing``-th point of ``line`` (fence posts)."""
    idx = np.arange(0, len(line), max(1, spacing))
    segs = np.empty((len(idx), 2, 3), dtype=np.float32)
    segs[:, :, :2] = line[idx][:, None, :]
    segs[:, 0, 2] = z_low_m
    segs[:, 1, 2] = z_high_m
    return segs
