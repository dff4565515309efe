"""Procedural rivers: a bending centre-line with a varying width, banks, tributaries, bridges.

World frame: x east, y north, z up, metres; headings are counter-clockwise from +x.
This module holds a river's geometry and the questions the simulator asks of it (where
a point lies, which bridge it hits); ``core.sim.river_generation.make_river`` draws one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core.sim.boxes import Box
from core.sim.presets import RiverPreset
from core.sim.world_raster import WorldRaster

SAMPLE_SPACING_M = 0.5  # centre-line resolution; matches the default raster cell
PIER_HALF_SIZE_M = 1.2
PIER_BANK_OFFSET_M = 2.5  # pier centre this far outside the water edge


@dataclass(frozen=True)
class Bridge:
    """A deck box spanning the river across its local tangent, carried by piers on the banks."""

    s_m: float  # arc length of the deck centre along the main river
    center: tuple[float, float]
    heading_rad: float  # local river tangent; the deck spans across it
    half_length_m: float  # half of the deck's extent along the river
    half_span_m: float  # half of the deck's extent across the river
    z_bottom_m: float
    z_top_m: float
    water_half_width_m: float  # half the river width under the deck

    @cached_property
    def deck(self) -> Box:
        """The deck box."""
        return Box(
            self.center,
            self.heading_rad,
            self.half_length_m,
            self.half_span_m,
            self.z_bottom_m,
            self.z_top_m,
        )

    @cached_property
    def boxes(self) -> tuple[Box, ...]:
        """Deck and piers; piers stand on the banks, just outside the water and at the ends."""
        c, s = np.cos(self.heading_rad), np.sin(self.heading_rad)
        piers = []
        half = min(PIER_HALF_SIZE_M, self.half_length_m)
        for v in (
            self.water_half_width_m + PIER_BANK_OFFSET_M,
            self.half_span_m - PIER_HALF_SIZE_M,
        ):
            for side in (-1.0, 1.0):
                cx = self.center[0] - side * v * s
                cy = self.center[1] + side * v * c
                piers.append(
                    Box(
                        (float(cx), float(cy)),
                        self.heading_rad,
                        half,
                        PIER_HALF_SIZE_M,
                        0.0,
                        self.z_bottom_m,
                    )
                )
        return (self.deck, *piers)

    @cached_property
    def bounding_radius_m(self) -> float:
        """Horizontal radius around ``center`` that holds the deck and every pier."""
        return float(np.hypot(self.half_span_m, self.half_length_m))

    def contains(self, x: float, y: float, z: float) -> bool:
        """Whether the point lies inside the deck or a pier (a collision)."""
        return any(b.contains(x, y, z) for b in self.boxes)

    def corners_xy(self) -> np.ndarray:
        """The four deck footprint corners, shape (4, 2)."""
        return self.deck.corners[[0, 1, 3, 2], :2].copy()


@dataclass(frozen=True)
class Tributary:
    """A side branch: water the camera sees, outside the corridor the drone must keep to."""

    junction_s_m: float
    centerline: np.ndarray  # (M, 2)
    widths: np.ndarray  # (M,)


@dataclass(frozen=True)
class RiverLocation:
    """Where a horizontal position lies relative to the main river."""

    inside_map: bool
    index: int  # nearest centre-line sample
    s_m: float  # arc length of the projection (may be < 0 before the source)
    lateral_m: float  # signed offset, positive to the left of the flow
    heading_rad: float  # local tangent heading
    half_width_m: float


@dataclass(frozen=True, eq=False)
class River:
    """Geometry of one procedural river plus its precomputed world rasters."""

    preset: RiverPreset
    seed: int
    centerline: np.ndarray  # (N, 2)
    arc_length: np.ndarray  # (N,)
    headings: np.ndarray  # (N,) tangent heading
    widths: np.ndarray  # (N,)
    tributaries: tuple[Tributary, ...]
    bridges: tuple[Bridge, ...]
    segment_length_m: float
    raster: WorldRaster = field(repr=False)

    @property
    def length_m(self) -> float:
        """Total centre-line arc length."""
        return float(self.arc_length[-1])

    @property
    def n_segments(self) -> int:
        """Number of reward segments along the arc length."""
        return int(np.ceil(self.length_m / self.segment_length_m - 1e-9))

    @property
    def tangents(self) -> np.ndarray:
        """(N, 2) unit tangents."""
        return np.stack([np.cos(self.headings), np.sin(self.headings)], axis=1)

    @property
    def normals(self) -> np.ndarray:
        """(N, 2) unit normals pointing to the left bank."""
        return np.stack([-np.sin(self.headings), np.cos(self.headings)], axis=1)

    @property
    def left_bank(self) -> np.ndarray:
        """(N, 2) left water edge."""
        return self.centerline + self.normals * (self.widths[:, None] / 2)

    @property
    def right_bank(self) -> np.ndarray:
        """(N, 2) right water edge."""
        return self.centerline - self.normals * (self.widths[:, None] / 2)

    @cached_property
    def boxes(self) -> tuple[Box, ...]:
        """Every bridge deck and pier of the river."""
        return tuple(box for bridge in self.bridges for box in bridge.boxes)

    @cached_property
    def box_corners(self) -> np.ndarray:
        """(n_boxes, 8, 3) corners of ``boxes``, for vectorised projection."""
        return np.array([b.corners for b in self.boxes]).reshape(-1, 8, 3)

    def box_distances(self, x: float, y: float, index: list[int]) -> list[float]:
        """Horizontal distances from (x, y) to the centres of ``boxes[index]``."""
        return [math.hypot(self.boxes[i].center[0] - x, self.boxes[i].center[1] - y) for i in index]

    def index_at(self, s_m: float) -> int:
        """Centre-line sample nearest to arc length ``s_m`` (clamped to the river)."""
        i = round(float(s_m) / SAMPLE_SPACING_M)
        return min(max(i, 0), len(self.arc_length) - 1)

    def point_at(self, s_m: float) -> tuple[float, float]:
        """Centre-line point at arc length ``s_m``."""
        p = self.centerline[self.index_at(s_m)]
        return float(p[0]), float(p[1])

    def heading_at(self, s_m: float) -> float:
        """Tangent heading at arc length ``s_m``."""
        return float(self.headings[self.index_at(s_m)])

    def width_at(self, s_m: float) -> float:
        """Water width at arc length ``s_m``."""
        return float(self.widths[self.index_at(s_m)])

    def segment_of(self, s_m: float) -> int:
        """Reward segment index of arc length ``s_m`` (clamped to [0, n_segments))."""
        k = int(np.floor(s_m / self.segment_length_m))
        return min(max(k, 0), self.n_segments - 1)

    def locate(self, x: float, y: float) -> RiverLocation:
        """Project a horizontal position on the main river via the nearest-sample raster."""
        r = self.raster
        col = int(np.floor((x - r.origin[0]) / r.cell_m))
        row = int(np.floor((y - r.origin[1]) / r.cell_m))
        inside = 0 <= row < r.nearest_index.shape[0] and 0 <= col < r.nearest_index.shape[1]
        if inside:
            i = int(r.nearest_index[row, col])
        else:
            # Off the map: fall back to the brute-force nearest sample, so callers still
            # get a meaningful (far) location.
            d2 = (self.centerline[:, 0] - x) ** 2 + (self.centerline[:, 1] - y) ** 2
            i = int(np.argmin(d2))
        heading = float(self.headings[i])
        c, s = np.cos(heading), np.sin(heading)
        dx, dy = x - self.centerline[i, 0], y - self.centerline[i, 1]
        along = dx * c + dy * s
        lateral = -dx * s + dy * c
        return RiverLocation(
            inside_map=inside,
            index=i,
            s_m=float(self.arc_length[i] + along),
            lateral_m=float(lateral),
            heading_rad=heading,
            half_width_m=float(self.widths[i] / 2),
        )

    def bridge_at(self, x: float, y: float, z: float) -> Bridge | None:
        """The bridge whose deck box contains the point, if any."""
        for bridge in self.bridges:
            bx, by = bridge.center
            # Cheap reject first: the step loop asks this every step.
            if abs(x - bx) > bridge.half_span_m + bridge.half_length_m:
                continue
            if abs(y - by) > bridge.half_span_m + bridge.half_length_m:
                continue
            if bridge.contains(x, y, z):
                return bridge
        return None
