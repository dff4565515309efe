"""Oriented boxes standing on the ground plane: bridge decks and their piers."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np

# Corner k of a box has local signs (u, v, w) = bits of k: u = bit 0, v = bit 1, w = bit 2
# (w: 0 bottom, 1 top). Each face lists its corners in order around its edge.
FACES: Final = (
    (1, 3, 7, 5),  # +u: faces downstream along the river
    (0, 4, 6, 2),  # -u: faces upstream
    (2, 6, 7, 3),  # +v
    (0, 1, 5, 4),  # -v
    (4, 5, 7, 6),  # top
    (0, 2, 3, 1),  # underside
)
FACE_UP, FACE_UNDER = 4, 5


@dataclass(frozen=True)
class Box:
    """A box aligned with heading ``heading_rad`` (local u axis) in the horizontal plane."""

    center: tuple[float, float]
    heading_rad: float
    half_u_m: float
    half_v_m: float
    z_bottom_m: float
    z_top_m: float

    def contains(self, x: float, y: float, z: float) -> bool:
        """Whether a world point lies inside the box."""
        dx, dy = x - self.center[0], y - self.center[1]
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return (
            abs(dx * c + dy * s) <= self.half_u_m
            and abs(-dx * s + dy * c) <= self.half_v_m
            and self.z_bottom_m <= z <= self.z_top_m
        )

    @cached_property
    def corners(self) -> np.ndarray:
        """(8, 3) world corners, indexed as described for ``FACES``."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        out = np.empty((8, 3))
        for k in range(8):
            su = 1.0 if k & 1 else -1.0
            sv = 1.0 if k & 2 else -1.0
            u, v = su * self.half_u_m, sv * self.half_v_m
            out[k, 0] = self.center[0] + u * c - v * s
            out[k, 1] = self.center[1] + u * s + v * c
            out[k, 2] = self.z_top_m if k & 4 else self.z_bottom_m
        return out

    @cached_property
    def bounding_radius_m(self) -> float:
        """Horizontal radius of a circle around the footprint."""
        return math.hypot(self.half_u_m, self.half_v_m)

    def visible_faces(self, x: float, y: float, z: float) -> list[int]:
        """Faces whose outer side the point (a camera) looks at."""
        dx, dy = x - self.center[0], y - self.center[1]
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        u, v = dx * c + dy * s, -dx * s + dy * c
        faces = []
        if u > self.half_u_m:
            faces.append(0)
        elif u < -self.half_u_m:
            faces.append(1)
        if v > self.half_v_m:
            faces.append(2)
        elif v < -self.half_v_m:
            faces.append(3)
        if z > self.z_top_m:
            faces.append(FACE_UP)
        elif z < self.z_bottom_m:
            faces.append(FACE_UNDER)
        return faces
