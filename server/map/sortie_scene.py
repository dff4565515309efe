"""The scene nodes of one sortie under ``/sorties/{id}``, updated through their handles.

Scene tree (every child is in the sortie's world frame: x east, y north, z up, metres;
the root node carries only the sortie's slot offset in the shared map):

    /sorties/{id}                      root frame, translated to the sortie's slot
    /sorties/{id}/river/...            water, banks, centre line, tributaries, ground,
                                       water_polygons/{k} (surveyed outlines)
    /sorties/{id}/river/corridor/...   lateral limits as curtains between the altitude band
    /sorties/{id}/river/bridges/{k}/{deck,pier_j}
    /sorties/{id}/drone                body frame (FLU: x nose, y left, z up) at the pose
    /sorties/{id}/drone/fpv            camera frustum (OpenCV axes) showing the FPV image
    /sorties/{id}/drone/label          "sortie {id}" (and "ended")
    /sorties/{id}/trajectory/{k}/...   dots and lines (``TrajectoryTrack``)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import viser

from core.runner.types import VehiclePose
from core.sim.config import RiverConfig
from core.sim.kinematics import Pose
from server.map.frames import (
    MapPose,
    as_map_pose,
    body_wxyz_in_world,
    camera_wxyz_in_body,
    vertical_fov_rad,
)
from server.map.geometry import RiverGeometry, WaterBody
from server.map.river_mesh import (
    dashed_segments,
    inside_water,
    polygon_mesh,
    polyline_segments,
    posts,
    ribbon_mesh,
    segments_outside,
    wall_mesh,
)
from server.map.trajectory import TrajectoryTrack

WATER_RGB = (58, 132, 196)
BANK_RGB = (150, 120, 80)
CENTERLINE_RGB = (235, 235, 235)
GROUND_RGB = (112, 148, 92)
CORRIDOR_RGB = (255, 196, 0)
DECK_RGB = (150, 150, 150)
PIER_RGB = (95, 95, 95)
FRUSTUM_RGB = (30, 30, 30)
ENDED_FRUSTUM_RGB = (160, 160, 160)
GROUND_MARGIN_M = 60.0
CORRIDOR_OPACITY = 0.08
FRUSTUM_SCALE_M = 6.0
DRONE_AXES_M = 3.0
POST_EVERY = 10  # corridor fence posts at every 10th corridor point (~20 m)


@dataclass(frozen=True)
class FpvCamera:
    """The drone camera drawn as the frustum: horizontal FOV, pitch below the nose, w/h."""

    fov_deg: float = 90.0
    pitch_deg: float = 15.0
    aspect: float = 640 / 480

    @classmethod
    def from_config(cls, config: RiverConfig) -> FpvCamera:
        """The simulator camera of ``config`` (its FOV, pitch and display aspect)."""
        w, h = config.display_size
        return cls(config.fov_deg, config.pitch_deg, w / h)


PoseLike = MapPose | VehiclePose | Pose | tuple[float, float, float, float]


class SortieScene:
    """Handles of one sortie; callers hold ``MapServer``'s lock and its ``atomic()``."""

    def __init__(
        self,
        scene: viser.SceneApi,
        sortie_id: str,
        geometry: RiverGeometry,
        offset_xy: tuple[float, float],
        camera: FpvCamera,
        fpv_size: tuple[int, int],
        jpeg_quality: int,
    ) -> None:
        self.root = f"/sorties/{sortie_id}"
        self.sortie_id = sortie_id
        self.geometry = geometry
        self.offset_xy = offset_xy
        self.ended = False
        self.last_pose: MapPose | None = None
        self._fpv_size = fpv_size
        self._scene = scene
        self._root = scene.add_frame(
            self.root, show_axes=False, position=(offset_xy[0], offset_xy[1], 0.0)
        )
        self._draw_river(geometry)
        self._drone = scene.add_frame(
            f"{self.root}/drone",
            axes_length=DRONE_AXES_M,
            axes_radius=0.15,
            visible=False,  # until the first pose arrives
        )
        self._fpv = scene.add_camera_frustum(
            f"{self.root}/drone/fpv",
            fov=vertical_fov_rad(camera.fov_deg, camera.aspect),
            aspect=camera.aspect,
            scale=FRUSTUM_SCALE_M,
            thickness=0.12,
            color=FRUSTUM_RGB,
            format="jpeg",
            jpeg_quality=jpeg_quality,
            wxyz=camera_wxyz_in_body(math.radians(camera.pitch_deg)),
        )
        self._label = scene.add_label(
            f"{self.root}/drone/label", f"sortie {sortie_id}", position=(0.0, 0.0, 3.0)
        )
        self.trajectory = TrajectoryTrack(scene, self.root)

    # ------------------------------------------------------------------ updates
    def update_drone(self, pose: PoseLike, fpv_rgb: np.ndarray | None) -> None:
        """Move the drone frame to ``pose``; show ``fpv_rgb`` (downscaled) on the frustum."""
        p = as_map_pose(pose)
        small = downscale_fpv(fpv_rgb, self._fpv_size) if fpv_rgb is not None else None
        self._drone.position = (p.x_m, p.y_m, p.z_m)
        self._drone.wxyz = body_wxyz_in_world(p.yaw_rad)
        if not self._drone.visible:
            self._drone.visible = True
        if small is not None:
            self._fpv.image = small
        self.trajectory.start_at((p.x_m, p.y_m, p.z_m))
        self.last_pose = p

    def add_step(self, pose: PoseLike, intervened: bool, done: bool) -> None:
        """Extend the trajectory with the position a step reached."""
        p = as_map_pose(pose)
        self.trajectory.add((p.x_m, p.y_m, p.z_m), bool(intervened), bool(done))

    def end(self) -> None:
        """Mark the sortie ended: its last point orange, the frustum greyed, the label says so."""
        if self.ended:
            return
        self.ended = True
        self.trajectory.mark_end()
        self._fpv.color = ENDED_FRUSTUM_RGB
        self._label.text = f"sortie {self.sortie_id} · ended"

    def remove(self) -> None:
        """Remove every node of the sortie (viser removes the subtree)."""
        self._root.remove()

    def bounds_center(self) -> tuple[np.ndarray, float]:
        """Centre (3,) of the sortie's water in the map frame, and its horizontal extent (m)."""
        lo, hi = self.geometry.bounds_xy()
        centre = (lo + hi) / 2 + np.asarray(self.offset_xy)
        return np.array([centre[0], centre[1], 0.0]), float(np.max(hi - lo))

    # ------------------------------------------------------------------ river
    def _draw_river(self, g: RiverGeometry) -> None:
        base = f"{self.root}/river"
        lo, hi = g.bounds_xy()
        lo, hi = lo - GROUND_MARGIN_M, hi + GROUND_MARGIN_M
        ground = np.array(
            [
                [lo[0], lo[1], -0.05],
                [hi[0], lo[1], -0.05],
                [hi[0], hi[1], -0.05],
                [lo[0], hi[1], -0.05],
            ],
            dtype=np.float32,
        )
        self._scene.add_mesh_simple(
            f"{base}/ground",
            ground,
            np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=GROUND_RGB,
            side="double",
            cast_shadow=False,
        )
        if g.main is not None:
            self._draw_water(f"{base}/main", g.main)
            self._scene.add_line_segments(
                f"{base}/main/centerline",
                dashed_segments(g.main.centerline, 0.08, every=2),
                CENTERLINE_RGB,
                thickness=0.3,
            )
        for k, trib in enumerate(g.tributaries):
            # A tributary starts on the main centre line: its edges are not drawn across
            # the main river's water.
            self._draw_water(f"{base}/tributaries/{k}", trib, within=g.main)
        for k, ring in enumerate(g.water_polygons):
            verts, faces = polygon_mesh(ring, 0.0)
            self._scene.add_mesh_simple(
                f"{base}/water_polygons/{k}/water",
                verts,
                faces,
                color=WATER_RGB,
                side="double",
                cast_shadow=False,
            )
            closed = np.vstack([ring, ring[:1]])
            self._scene.add_line_segments(
                f"{base}/water_polygons/{k}/banks",
                polyline_segments(closed, 0.05),
                BANK_RGB,
                thickness=0.6,
            )
        if g.corridor is not None:
            c = g.corridor
            z_lo, z_hi = c.altitude_band_m
            # The simulator's two limits are named as its sides; other fences by number.
            names = (
                ("left", "right") if len(c.fences) == 2 else tuple(map(str, range(len(c.fences))))
            )
            for side, line in zip(names, c.fences, strict=True):
                verts, faces = wall_mesh(line, z_lo, z_hi)
                self._scene.add_mesh_simple(
                    f"{base}/corridor/{side}_wall",
                    verts,
                    faces,
                    color=CORRIDOR_RGB,
                    opacity=CORRIDOR_OPACITY,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                )
                edges = np.concatenate(
                    [
                        polyline_segments(line, z_lo),
                        polyline_segments(line, z_hi),
                        posts(line, z_lo, z_hi, POST_EVERY),
                    ]
                )
                self._scene.add_line_segments(
                    f"{base}/corridor/{side}_edges", edges, CORRIDOR_RGB, thickness=0.15
                )
        for k, bridge in enumerate(g.bridges):
            for name, box, rgb in (
                ("deck", bridge.deck, DECK_RGB),
                *((f"pier_{j}", pier, PIER_RGB) for j, pier in enumerate(bridge.piers)),
            ):
                self._scene.add_box(
                    f"{base}/bridges/{k}/{name}",
                    color=rgb,
                    dimensions=(2 * box.half_u_m, 2 * box.half_v_m, box.z_top_m - box.z_bottom_m),
                    position=(box.center[0], box.center[1], (box.z_bottom_m + box.z_top_m) / 2),
                    wxyz=body_wxyz_in_world(box.heading_rad),
                )

    def _draw_water(self, name: str, water: WaterBody, within: WaterBody | None = None) -> None:
        verts, faces = ribbon_mesh(water.left_bank, water.right_bank, 0.0)
        self._scene.add_mesh_simple(
            f"{name}/water", verts, faces, color=WATER_RGB, side="double", cast_shadow=False
        )
        edges = []
        for edge in (water.left_bank, water.right_bank):
            segs = polyline_segments(edge, 0.05)
            if within is not None:
                wet = inside_water(edge, within.centerline, within.left_bank, within.right_bank)
                segs = segments_outside(segs, wet)
            edges.append(segs)
        banks = np.concatenate(edges)
        self._scene.add_line_segments(f"{name}/banks", banks, BANK_RGB, thickness=0.6)


def downscale_fpv(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An (H, W, 3) uint8 FPV frame shrunk to ``size`` = (width, height) for the frustum."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"fpv_rgb must be an (H, W, 3) uint8 image, got {arr.shape} {arr.dtype}")
    if (arr.shape[1], arr.shape[0]) == size:
        return arr
    return cv2.resize(arr, size, interpolation=cv2.INTER_AREA)
