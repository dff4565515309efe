"""Catmull-Rom splines and arc-length resampling for river centre-lines and widths."""

from __future__ import annotations

import numpy as np


def catmull_rom(control: np.ndarray, samples_per_segment: int) -> np.ndarray:
    """Uniform Catmull-Rom curve through ``control`` (n, d) points, n >= 2.

    The curve passes through every control point; the end tangents come from mirrored
    phantom points. Returns ((n - 1) * samples_per_segment + 1, d) samples.
    """
    ctrl = np.asarray(control, dtype=np.float64)
    if ctrl.ndim != 2 or len(ctrl) < 2:
        raise ValueError(f"need at least 2 control points of shape (n, d), got {ctrl.shape}")
    if samples_per_segment < 1:
        raise ValueError(f"samples_per_segment must be >= 1, got {samples_per_segment}")
    p = np.vstack([2 * ctrl[0] - ctrl[1], ctrl, 2 * ctrl[-1] - ctrl[-2]])
    p0, p1, p2, p3 = p[:-3], p[1:-2], p[2:-1], p[3:]  # (n - 1, d) each
    t = (np.arange(samples_per_segment) / samples_per_segment)[None, :, None]  # (1, k, 1)
    a, b, c, d = (x[:, None, :] for x in (p0, p1, p2, p3))
    seg = 0.5 * (
        2 * b + (c - a) * t + (2 * a - 5 * b + 4 * c - d) * t**2 + (-a + 3 * b - 3 * c + d) * t**3
    )  # (n - 1, k, d)
    return np.vstack([seg.reshape(-1, ctrl.shape[1]), ctrl[-1:]])


def resample_by_arc_length(
    points: np.ndarray, spacing: float, length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` metres along a dense 2-D polyline, up to ``length``.

    Returns (points (m, 2), headings (m,)). Raises ``ValueError`` if the polyline is
    shorter than ``length``.
    """
    seg = np.diff(points, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    if arc[-1] + 1e-9 < length:
        raise ValueError(f"polyline is {arc[-1]:.1f} m long, shorter than {length:.1f} m")
    s = np.arange(round(length / spacing) + 1) * spacing
    out = np.column_stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])])
    d = np.gradient(out, axis=0)
    return out, np.arctan2(d[:, 1], d[:, 0])
