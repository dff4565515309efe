"""Ray-cast rendering of the first-person view: water mask and RGB.

Ground: every pixel's ray meets the ground plane at a point obtained from the camera's
precomputed rays (rotate by yaw, scale by altitude); the point is looked up in the
river's rasters with ``cv2.remap``. Bridges: a slab test of the rays against each deck
box near the drone, limited to the box's projected bounding rectangle. Sky: the rows
above the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from core.sim.camera import Camera
from core.sim.kinematics import Pose
from core.sim.river import Bridge, River
from core.sim.world_raster import WorldRaster

BRIDGE_RANGE_M = 400.0  # farther decks are a few pixels at most; skip them
HAZE_DISTANCE_M = 450.0
SKY_ZENITH_RGB = np.array([88, 140, 212], dtype=np.float32)
SKY_HORIZON_RGB = np.array([196, 218, 236], dtype=np.float32)
HAZE_RGB = np.array([182, 200, 214], dtype=np.float32)
# Deck faces, shaded by orientation: top, underside, along-river faces, ends.
DECK_TOP_RGB = (172, 170, 164)
DECK_UNDER_RGB = (64, 62, 60)
DECK_FRONT_RGB = (122, 118, 110)
DECK_END_RGB = (142, 138, 128)
FACE_COLORS = np.array([DECK_FRONT_RGB, DECK_END_RGB, DECK_TOP_RGB, DECK_UNDER_RGB], np.uint8)


@dataclass(frozen=True)
class BridgeHit:
    """Pixels of one image rectangle where a ray meets a deck before the ground."""

    rows: slice
    cols: slice
    hit: np.ndarray  # (h, w) bool inside the rectangle
    face: np.ndarray  # (h, w) int8 index into FACE_COLORS


def ground_maps(camera: Camera, raster: WorldRaster, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Raster (col, row) coordinates of the ground point of every below-horizon pixel."""
    k = max(pose.z, 1e-3) / raster.cell_m
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    # remap samples pixel i over [i - 0.5, i + 0.5); raster cell i covers [i, i + 1).
    gx = (pose.x - raster.origin[0]) / raster.cell_m - 0.5
    gy = (pose.y - raster.origin[1]) / raster.cell_m - 0.5
    a, b = camera.ground_a, camera.ground_b
    mapx = cv2.addWeighted(a, k * c, b, k * s, gx)
    mapy = cv2.addWeighted(a, k * s, b, -k * c, gy)
    return mapx, mapy


def _bridge_rectangle(camera: Camera, bridge: Bridge, pose: Pose) -> tuple[slice, slice] | None:
    """Image rectangle that can contain the deck, or None when it is out of view."""
    corners = bridge.corners_xy()
    pts = np.concatenate(
        [
            np.column_stack([corners, np.full(4, bridge.z_bottom_m)]),
            np.column_stack([corners, np.full(4, bridge.z_top_m)]),
        ]
    )
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    dx, dy, dz = pts[:, 0] - pose.x, pts[:, 1] - pose.y, pts[:, 2] - pose.z
    body = np.column_stack([dx * c + dy * s, dx * s - dy * c, -dz])
    col, row, depth = camera.project(body)
    if np.all(depth <= 0):
        return None
    if np.any(depth <= 0.05):
        # Part of the box is beside or behind the camera: its projection is unbounded.
        return slice(0, camera.height), slice(0, camera.width)
    c0 = max(int(np.floor(col.min())), 0)
    c1 = min(int(np.ceil(col.max())) + 1, camera.width)
    r0 = max(int(np.floor(row.min())), 0)
    r1 = min(int(np.ceil(row.max())) + 1, camera.height)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def bridge_hits(camera: Camera, river: River, pose: Pose) -> list[BridgeHit]:
    """Deck pixels of every bridge in view (slab test of the rays against the boxes)."""
    hits: list[BridgeHit] = []
    for bridge in river.bridges:
        bx, by = bridge.center
        if math.hypot(bx - pose.x, by - pose.y) > BRIDGE_RANGE_M + bridge.half_span_m:
            continue
        rect = _bridge_rectangle(camera, bridge, pose)
        if rect is None:
            continue
        rows, cols = rect
        fwd, right = camera.fwd[rows, cols], camera.right[rows, cols]
        down = camera.down[rows, cols]
        rel = pose.yaw - bridge.heading_rad
        cr, sr = math.cos(rel), math.sin(rel)
        du = cv2.addWeighted(fwd, cr, right, sr, 0.0)
        dv = cv2.addWeighted(fwd, sr, right, -cr, 0.0)
        cb, sb = math.cos(bridge.heading_rad), math.sin(bridge.heading_rad)
        ox, oy = pose.x - bx, pose.y - by
        ou, ov = ox * cb + oy * sb, -ox * sb + oy * cb
        with np.errstate(divide="ignore", invalid="ignore"):
            tu1 = (-bridge.half_length_m - ou) / du
            tu2 = (bridge.half_length_m - ou) / du
            tv1 = (-bridge.half_span_m - ov) / dv
            tv2 = (bridge.half_span_m - ov) / dv
            # Up is -down in the body frame.
            inv_up = -camera.inv_down[rows, cols]
            tw1 = (bridge.z_bottom_m - pose.z) * inv_up
            tw2 = (bridge.z_top_m - pose.z) * inv_up
        near_u, far_u = np.fmin(tu1, tu2), np.fmax(tu1, tu2)
        near_v, far_v = np.fmin(tv1, tv2), np.fmax(tv1, tv2)
        near_w, far_w = np.fmin(tw1, tw2), np.fmax(tw1, tw2)
        t_near = np.fmax(np.fmax(near_u, near_v), near_w)
        t_far = np.fmin(np.fmin(far_u, far_v), far_w)
        t_ground = camera.ground_t[rows, cols] * pose.z
        hit = (t_near <= t_far) & (t_far > 0) & (t_near < t_ground)
        if not hit.any():
            continue
        face = np.where(t_near == near_u, 0, np.where(t_near == near_v, 1, 2)).astype(np.int8)
        # Seen from below, the horizontal face is the underside.
        face[(face == 2) & (down < 0)] = 3
        hits.append(BridgeHit(rows=rows, cols=cols, hit=hit, face=face))
    return hits


def render_water_mask(camera: Camera, river: River, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth water mask (H, W) float32 in {0, 1} and the (H, W) bool deck pixels."""
    mask = np.zeros((camera.height, camera.width), dtype=np.float32)
    mapx, mapy = ground_maps(camera, river.raster, pose)
    mask[camera.horizon_row :] = cv2.remap(
        river.raster.water,
        mapx,
        mapy,
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    deck = np.zeros((camera.height, camera.width), dtype=bool)
    for h in bridge_hits(camera, river, pose):
        deck[h.rows, h.cols] |= h.hit
    mask[deck] = 0.0
    return mask, deck


def sky_rows(camera: Camera) -> np.ndarray:
    """The (horizon_row, W, 3) uint8 sky gradient above the horizon."""
    n = camera.horizon_row
    if n == 0:
        return np.zeros((0, camera.width, 3), dtype=np.uint8)
    t = (np.arange(n, dtype=np.float32) / max(n - 1, 1))[:, None]  # 0 at top, 1 at horizon
    rows = SKY_ZENITH_RGB * (1 - t) + SKY_HORIZON_RGB * t
    return np.repeat(rows[:, None, :], camera.width, axis=1).clip(0, 255).astype(np.uint8)


def render_rgb(camera: Camera, river: River, pose: Pose, sky: np.ndarray) -> np.ndarray:
    """First-person RGB frame (H, W, 3) uint8: sky, textured ground and water, bridges."""
    out = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
    hr = camera.horizon_row
    out[:hr] = sky
    mapx, mapy = ground_maps(camera, river.raster, pose)
    ground = out[hr:]
    cv2.remap(
        river.raster.color,
        mapx,
        mapy,
        cv2.INTER_LINEAR,
        dst=ground,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(78, 116, 54),
    )
    _apply_haze(camera, pose, ground)
    for h in bridge_hits(camera, river, pose):
        region = out[h.rows, h.cols]
        region[h.hit] = FACE_COLORS[h.face[h.hit]]
    return out


def _apply_haze(camera: Camera, pose: Pose, ground: np.ndarray) -> None:
    """Blend far ground rows into the haze colour (only the band near the horizon)."""
    dist = camera.ground_a[:, camera.width // 2] * pose.z  # (rows,) forward distance
    alpha = 1.0 - np.exp(-dist / HAZE_DISTANCE_M)
    band = np.nonzero(alpha > 0.08)[0]
    if band.size == 0:
        return
    last = int(band[-1]) + 1
    a = alpha[:last, None, None].astype(np.float32)
    blended = ground[:last].astype(np.float32) * (1 - a) + HAZE_RGB * a
    ground[:last] = blended.astype(np.uint8)
