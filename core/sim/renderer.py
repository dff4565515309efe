"""Ray-cast rendering of the first-person view: water mask and RGB.

Ground: every pixel's ray meets the ground plane at a point obtained from the camera's
precomputed rays (rotate by yaw, scale by altitude); the point is looked up in the
river's rasters with ``cv2.remap``. Bridges: decks and piers are boxes, so their visible
faces project to convex polygons (clipped at the near plane) that are filled over the
ground, farthest first. Sky: the rows above the horizon (the camera has no roll).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from core.sim.boxes import FACES
from core.sim.camera import Camera
from core.sim.kinematics import Pose
from core.sim.river import River
from core.sim.world_raster import WorldRaster

BRIDGE_RANGE_M = 400.0  # farther decks are a few pixels at most; skip them
HAZE_DISTANCE_M = 450.0
HAZE_MIN_ALPHA = 0.12  # nearer rows are left as they are: the blend is not free
SKY_ZENITH_RGB = np.array([88, 140, 212], dtype=np.float32)
SKY_HORIZON_RGB = np.array([196, 218, 236], dtype=np.float32)
HAZE_RGB = np.array([182, 200, 214], dtype=np.float32)
NEAR_PLANE_M = 0.05
_SHIFT = 4  # fixed-point bits for the polygon fills
_COORD_LIMIT = 1e5  # pixels; far beyond any image, safe for int32 at _SHIFT bits
FACE_INDEX = np.array(FACES, dtype=np.intp)  # (6, 4) corner indices per face
# Box faces shaded by orientation, in boxes.FACES order: +u, -u, +v, -v, top, underside.
FACE_COLORS = np.array(
    [
        (124, 120, 112),
        (124, 120, 112),
        (146, 142, 132),
        (146, 142, 132),
        (176, 174, 168),
        (66, 64, 62),
    ],
    dtype=np.uint8,
)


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


@dataclass(frozen=True)
class FacePolygon:
    """One visible box face projected into the image (pixel centres at integers)."""

    face: int  # index into boxes.FACES
    points: np.ndarray  # (n, 2) int32 (col, row) in fixed point (_SHIFT bits), near-clipped
    distance_m: float  # from the camera to the box centre, for painter's ordering


def _to_camera(camera: Camera, pts: np.ndarray, pose: Pose) -> np.ndarray:
    """World points (..., 3) to camera coordinates (..., 3) = (x right, y down, z forward)."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    p = math.radians(camera.pitch_deg)
    rel = pts - np.array([pose.x, pose.y, pose.z])
    # Rows: body (fwd, right, down) rotated by the pitch into the camera frame.
    rot = np.array(
        [
            [s, -c, 0.0],
            [-c * math.sin(p), -s * math.sin(p), -math.cos(p)],
            [c * math.cos(p), s * math.cos(p), -math.sin(p)],
        ]
    )
    return rel @ rot.T


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (n, 3) against z >= NEAR_PLANE_M."""
    out: list[np.ndarray] = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        a_in, b_in = a[2] >= NEAR_PLANE_M, b[2] >= NEAR_PLANE_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_PLANE_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _project(camera: Camera, cam_pts: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) in front of the camera to pixel (col, row) (..., 2)."""
    # Corners behind the camera get finite nonsense (never drawn) instead of warnings.
    inv_z = 1.0 / np.maximum(cam_pts[..., 2], 1e-6)
    out = np.empty((*cam_pts.shape[:-1], 2))
    out[..., 0] = camera.focal_x_px * cam_pts[..., 0] * inv_z + (camera.width / 2 - 0.5)
    out[..., 1] = camera.focal_y_px * cam_pts[..., 1] * inv_z + (camera.height / 2 - 0.5)
    return out


@dataclass(frozen=True)
class _ProjectedBoxes:
    """The river's boxes that may be in view, with their corners in the camera frame."""

    index: list[int]  # into river.boxes
    distance_m: list[float]
    cam_pts: np.ndarray  # (k, 8, 3) camera-frame corners
    fixed: np.ndarray  # (k, 8, 2) int32 fixed-point pixel corners (valid when all_front)
    all_front: list[bool]
    any_front: list[bool]


def _bridges_in_view(camera: Camera, river: River, pose: Pose) -> list[int]:
    """Indices into ``river.boxes`` of every box of the bridges that may be in view."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    half_fov = math.radians(camera.fov_deg) / 2
    out: list[int] = []
    start = 0
    # Plain floats: for two or three bridges this beats any array set-up.
    for bridge in river.bridges:
        n = len(bridge.boxes)
        dx, dy = bridge.center[0] - pose.x, bridge.center[1] - pose.y
        r = bridge.bounding_radius_m
        dist = math.hypot(dx, dy)
        fwd = dx * c + dy * s
        visible = dist <= r or (
            dist <= BRIDGE_RANGE_M + r
            and fwd >= -r
            and abs(math.atan2(dx * s - dy * c, fwd)) - math.asin(r / dist) <= half_fov
        )
        if visible:
            out.extend(range(start, start + n))
        start += n
    return out


def _project_boxes(camera: Camera, river: River, pose: Pose) -> _ProjectedBoxes | None:
    index = _bridges_in_view(camera, river, pose)
    if not index:
        return None
    cam_pts = _to_camera(camera, river.box_corners[index], pose)  # (k, 8, 3)
    n_front = np.count_nonzero(cam_pts[..., 2] >= NEAR_PLANE_M, axis=1).tolist()  # (k,)
    if not any(n_front):
        return None
    pix = _project(camera, cam_pts)  # (k, 8, 2); garbage where a corner is behind
    return _ProjectedBoxes(
        index=index,
        distance_m=river.box_distances(pose.x, pose.y, index),
        cam_pts=cam_pts,
        fixed=_fixed_points(pix),
        all_front=[n == 8 for n in n_front],
        any_front=[n > 0 for n in n_front],
    )


def _clipped_face(camera: Camera, cam_pts: np.ndarray, face: int) -> np.ndarray | None:
    clipped = _clip_near(cam_pts[FACE_INDEX[face]])
    if len(clipped) < 3:
        return None
    return _fixed_points(_project(camera, clipped))


def box_polygons(camera: Camera, river: River, pose: Pose) -> list[FacePolygon]:
    """Visible faces of the bridge decks and piers in view, farthest first."""
    proj = _project_boxes(camera, river, pose)
    if proj is None:
        return []
    polys: list[FacePolygon] = []
    for j, b in enumerate(proj.index):
        if not proj.any_front[j]:
            continue
        for face in river.boxes[b].visible_faces(pose.x, pose.y, pose.z):
            if proj.all_front[j]:
                pts: np.ndarray | None = proj.fixed[j, FACE_INDEX[face]]
            else:
                pts = _clipped_face(camera, proj.cam_pts[j], face)
            if pts is not None:
                polys.append(FacePolygon(face, pts, proj.distance_m[j]))
    polys.sort(key=lambda fp: -fp.distance_m)
    return polys


def box_silhouettes(camera: Camera, river: River, pose: Pose) -> list[np.ndarray]:
    """Fixed-point convex polygons covering every box pixel (for the mask: no shading).

    A convex box wholly in front of the camera projects to the convex hull of its
    corners; a box reaching behind the camera is drawn face by face after clipping.
    """
    proj = _project_boxes(camera, river, pose)
    if proj is None:
        return []
    out: list[np.ndarray] = []
    for j, b in enumerate(proj.index):
        if not proj.any_front[j]:
            continue
        if proj.all_front[j]:
            out.append(cv2.convexHull(proj.fixed[j]))
            continue
        for face in river.boxes[b].visible_faces(pose.x, pose.y, pose.z):
            pts = _clipped_face(camera, proj.cam_pts[j], face)
            if pts is not None:
                out.append(pts)
    return out


def _fixed_points(points: np.ndarray) -> np.ndarray:
    # Clamp before the fixed-point conversion so near-plane vertices cannot overflow.
    limit = _COORD_LIMIT * (1 << _SHIFT)
    scaled = np.clip(points * (1 << _SHIFT), -limit, limit)
    return np.rint(scaled, out=scaled).astype(np.int32)


def render_water_mask(camera: Camera, river: River, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth water mask (H, W) uint8 in {0, 1} and the (H, W) bool deck pixels."""
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    mapx, mapy = ground_maps(camera, river.raster, pose)
    cv2.remap(
        river.raster.water,
        mapx,
        mapy,
        cv2.INTER_NEAREST,
        dst=mask[camera.horizon_row :],
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    deck = np.zeros((camera.height, camera.width), dtype=np.uint8)
    # The ground is never in front of a box (both stand above it), so boxes simply cover it.
    polys = box_silhouettes(camera, river, pose)
    for poly in polys:
        cv2.fillConvexPoly(deck, poly, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    if polys:
        cv2.subtract(mask, deck, dst=mask)  # saturating: water stays only where no deck
    return mask, deck.view(bool)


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
        *cv2.convertMaps(mapx, mapy, cv2.CV_16SC2),  # fixed-point maps: ~40 % faster remap
        cv2.INTER_LINEAR,
        dst=ground,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(78, 116, 54),
    )
    _apply_haze(camera, pose, ground)
    for fp in box_polygons(camera, river, pose):
        color = tuple(int(v) for v in FACE_COLORS[fp.face])
        cv2.fillConvexPoly(out, fp.points, color, lineType=cv2.LINE_AA, shift=_SHIFT)
    return out


def _apply_haze(camera: Camera, pose: Pose, ground: np.ndarray) -> None:
    """Blend far ground rows into the haze colour (only the band near the horizon)."""
    dist = camera.ground_a[:, camera.width // 2] * pose.z  # (rows,) forward distance
    alpha = (1.0 - np.exp(-dist / HAZE_DISTANCE_M)).astype(np.float32)
    band = np.flatnonzero(alpha > HAZE_MIN_ALPHA)
    if band.size == 0:
        return
    last = int(band[-1]) + 1
    w_haze = np.repeat(alpha[:last, None], camera.width, axis=1)
    haze = np.empty_like(ground[:last])
    haze[:] = HAZE_RGB.astype(np.uint8)
    ground[:last] = cv2.blendLinear(ground[:last], haze, 1.0 - w_haze, w_haze)
