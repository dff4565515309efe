"""A first-person pinhole camera pitched down, with its per-pixel rays precomputed.

Body frame: forward (nose), right, down. The camera has no roll and looks ``pitch``
below the nose, so the horizon is a single image row and everything above it is sky.
All per-frame work only rotates these rays by the yaw and scales them by the altitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_GROUND_EPS = 1e-4  # rays this close to the horizon never meet the ground usefully


@dataclass(frozen=True, eq=False)
class Camera:
    """Rays of a (width x height) image; ``fov_deg`` is the horizontal field of view."""

    width: int
    height: int
    fov_deg: float
    pitch_deg: float
    focal_x_px: float  # horizontal focal length in pixels
    focal_y_px: float  # vertical; differs from focal_x_px when the image is squeezed
    horizon_row: int  # first row whose rays all go down
    ground_a: np.ndarray  # (H - horizon_row, W) forward metres per metre of altitude
    ground_b: np.ndarray  # (H - horizon_row, W) right metres per metre of altitude


def make_camera(
    width: int, height: int, fov_deg: float, pitch_deg: float, aspect: float | None = None
) -> Camera:
    """Precompute the rays of a camera; raises ``ValueError`` on a bad size or angle.

    ``aspect`` (width / height) of the field of view defaults to the image's own (square
    pixels). The policy's 128x128 mask uses the display's aspect instead: it is the
    display frame squeezed to a square, as a real frame is resized before segmentation.
    """
    if int(width) < 8 or int(height) < 8 or int(width) > 4096 or int(height) > 4096:
        raise ValueError(f"camera size must be within 8..4096 pixels, got {width}x{height}")
    if not 10.0 <= float(fov_deg) <= 170.0:
        raise ValueError(f"field of view must be within 10..170 degrees, got {fov_deg}")
    if not 0.0 <= float(pitch_deg) < 90.0:
        raise ValueError(f"camera pitch must be within [0, 90) degrees down, got {pitch_deg}")
    w, h = int(width), int(height)
    view_aspect = w / h if aspect is None else float(aspect)
    if not 0.1 <= view_aspect <= 10.0:
        raise ValueError(f"camera aspect must be within 0.1..10, got {aspect}")
    tan_half = np.tan(np.radians(fov_deg) / 2)
    focal_x = (w / 2) / tan_half
    focal_y = (h / 2) / (tan_half / view_aspect)
    xs = (np.arange(w) + 0.5 - w / 2) / focal_x
    ys = (np.arange(h) + 0.5 - h / 2) / focal_y
    x_c, y_c = np.meshgrid(xs, ys)  # (H, W); camera z = 1
    p = np.radians(pitch_deg)
    fwd = np.cos(p) - y_c * np.sin(p)
    down = np.sin(p) + y_c * np.cos(p)
    right = x_c
    row_down = down[:, 0]
    below = np.nonzero(row_down > _GROUND_EPS)[0]
    horizon_row = int(below[0]) if below.size else h
    g = slice(horizon_row, h)
    return Camera(
        width=w,
        height=h,
        fov_deg=float(fov_deg),
        pitch_deg=float(pitch_deg),
        focal_x_px=float(focal_x),
        focal_y_px=float(focal_y),
        horizon_row=horizon_row,
        ground_a=(fwd[g] / down[g]).astype(np.float32),
        ground_b=(right[g] / down[g]).astype(np.float32),
    )
