"""What the map draws of a site, as plain polylines and boxes in local metres.

Frame: the site's local world frame, x east, y north, z up, metres (the simulator's
world frame; a real site converts its GeoJSON to local metres first). A simulated
``River`` becomes a ``RiverGeometry`` through ``river_geometry``; any other source
builds one with ``RiverGeometry.from_polylines``, and a surveyed site (``spar sites
import``) through ``site_geometry``, so all are drawn by the same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.sim.boxes import Box
from core.sim.config import RiverConfig
from core.sim.corridor import CorridorLimits, limits_from_degrees
from core.sim.river import River
from core.vehicle.sites import SiteGeometry

DRAW_SPACING_M = 2.0  # polylines are thinned to about this spacing: enough for the eye


class GeometryError(ValueError):
    """A polyline or box the map cannot draw (wrong shape, too short, not finite)."""


def _polyline(name: str, points: object) -> np.ndarray:
    """``points`` as a finite (N, 2) float array with N >= 2, or ``GeometryError``."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
        raise GeometryError(f"{name} must be an (N, 2) polyline with N >= 2, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise GeometryError(f"{name} has non-finite coordinates")
    return arr


@dataclass(frozen=True, eq=False)
class WaterBody:
    """One stretch of water: its centre line and both water edges, each (N, 2)."""

    centerline: np.ndarray
    left_bank: np.ndarray
    right_bank: np.ndarray

    def __post_init__(self) -> None:
        for name in ("centerline", "left_bank", "right_bank"):
            object.__setattr__(self, name, _polyline(name, getattr(self, name)))
        if len(self.left_bank) != len(self.right_bank):
            # The water surface is a ribbon joining sample i of one edge to sample i
            # of the other, so both edges need the same sampling.
            raise GeometryError(
                f"left_bank and right_bank need the same number of points, got "
                f"{len(self.left_bank)} and {len(self.right_bank)}"
            )


def _water_body(centerline: object, left_bank: object, right_bank: object) -> WaterBody:
    """A ``WaterBody`` from anything array-like (checked as ``WaterBody`` checks it)."""
    return WaterBody(
        _polyline("centerline", centerline),
        _polyline("left_bank", left_bank),
        _polyline("right_bank", right_bank),
    )


@dataclass(frozen=True, eq=False)
class Corridor:
    """The flight volume: its lateral limits as fence polylines ((N, 2) each; the sim's
    left and right limits, or one closed ring around a surveyed site) and an altitude band."""

    fences: tuple[np.ndarray, ...]
    altitude_band_m: tuple[float, float]

    def __post_init__(self) -> None:
        if not self.fences:
            raise GeometryError("a corridor needs at least one fence polyline")
        fences = tuple(_polyline(f"corridor fence {k}", f) for k, f in enumerate(self.fences))
        object.__setattr__(self, "fences", fences)
        lo, hi = (float(v) for v in self.altitude_band_m)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise GeometryError(f"altitude band must be low < high, got {self.altitude_band_m}")
        object.__setattr__(self, "altitude_band_m", (lo, hi))


@dataclass(frozen=True)
class BridgeGeometry:
    """A bridge as oriented boxes: the deck and the piers carrying it."""

    deck: Box
    piers: tuple[Box, ...] = ()


@dataclass(frozen=True, eq=False)
class RiverGeometry:
    """Everything the map draws of one site (local metres, z up).

    The water is a river with banks (``main``, with its ``tributaries``) and/or outlines
    of water (``water_polygons``: closed rings, e.g. a surveyed polygon); at least one.
    """

    main: WaterBody | None
    tributaries: tuple[WaterBody, ...] = ()
    bridges: tuple[BridgeGeometry, ...] = ()
    corridor: Corridor | None = None
    label: str = ""
    water_polygons: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        rings = tuple(_polyline(f"water polygon {k}", r) for k, r in enumerate(self.water_polygons))
        if any(len(r) < 3 for r in rings):
            raise GeometryError("a water polygon needs at least 3 points")
        object.__setattr__(self, "water_polygons", rings)
        if self.main is None and not rings:
            raise GeometryError("a site needs water: a river with banks or a water polygon")

    @classmethod
    def from_polylines(
        cls,
        centerline: object,
        left_bank: object,
        right_bank: object,
        *,
        tributaries: Sequence[tuple[object, object, object]] = (),
        bridges: Sequence[BridgeGeometry] = (),
        corridor: Corridor | None = None,
        label: str = "",
    ) -> RiverGeometry:
        """A site given as polylines in local metres (e.g. a GeoJSON survey, projected).

        ``tributaries`` are (centre line, left edge, right edge) triples.
        """
        return cls(
            main=_water_body(centerline, left_bank, right_bank),
            tributaries=tuple(_water_body(c, lb, rb) for c, lb, rb in tributaries),
            bridges=tuple(bridges),
            corridor=corridor,
            label=label,
        )

    def bounds_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the horizontal bounding box of all water, each (2,)."""
        bodies = [w for w in (self.main, *self.tributaries) if w is not None]
        pts = np.vstack(
            [np.vstack([w.left_bank, w.right_bank]) for w in bodies] + list(self.water_polygons)
        )
        return pts.min(axis=0), pts.max(axis=0)


def thin_indices(n: int, step: int) -> np.ndarray:
    """Every ``step``-th index of ``range(n)``, always keeping the last one."""
    idx = np.arange(0, n, max(1, step))
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def offset_polyline(centerline: np.ndarray, offsets_m: np.ndarray) -> np.ndarray:
    """Points ``offsets_m`` to the left of each centre-line sample (negative: right).

    Normals come from the local direction of the polyline (central differences).
    """
    d = np.gradient(centerline, axis=0)  # (N, 2)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    normals = np.stack([-d[:, 1], d[:, 0]], axis=1)  # left of the direction of flow
    return centerline + normals * np.asarray(offsets_m, dtype=np.float64)[:, None]


def default_corridor_limits() -> CorridorLimits:
    """The simulator's default limits (``RiverConfig``'s altitude band and width scale)."""
    cfg = RiverConfig()
    return limits_from_degrees(cfg.altitude_band_m, cfg.yaw_limit_deg, cfg.corridor_width_scale)


def river_geometry(
    river: River,
    limits: CorridorLimits | None = None,
    *,
    spacing_m: float = DRAW_SPACING_M,
) -> RiverGeometry:
    """What the map draws of a simulated river, thinned to about ``spacing_m``.

    ``limits`` are the sortie's corridor (default: the simulator's defaults); its lateral
    limit is ``width_scale`` times the local half width, as ``corridor_violation`` checks.
    """
    if not spacing_m > 0:
        raise GeometryError(f"spacing_m must be > 0, got {spacing_m}")
    limits = limits if limits is not None else default_corridor_limits()
    ds = float(river.arc_length[1] - river.arc_length[0])
    idx = thin_indices(len(river.centerline), round(spacing_m / ds))
    centre = river.centerline[idx]
    half = river.widths[idx] / 2
    normals = river.normals[idx]
    main = WaterBody(centre, centre + normals * half[:, None], centre - normals * half[:, None])
    lateral = limits.width_scale * half
    corridor = Corridor(
        fences=(centre + normals * lateral[:, None], centre - normals * lateral[:, None]),
        altitude_band_m=limits.altitude_band_m,
    )
    tributaries = []
    for trib in river.tributaries:
        t_idx = thin_indices(len(trib.centerline), round(spacing_m / ds))
        t_centre, t_half = trib.centerline[t_idx], trib.widths[t_idx] / 2
        tributaries.append(
            WaterBody(
                t_centre, offset_polyline(t_centre, t_half), offset_polyline(t_centre, -t_half)
            )
        )
    bridges = tuple(BridgeGeometry(deck=b.deck, piers=b.boxes[1:]) for b in river.bridges)
    return RiverGeometry(
        main=main,
        tributaries=tuple(tributaries),
        bridges=bridges,
        corridor=corridor,
        label=f"{river.preset.name}/{river.seed}",
    )


def site_geometry(site: SiteGeometry) -> RiverGeometry:
    """What the map draws of a surveyed site (``spar sites import``), in its ENU metres.

    A centre-line site shows its banks at half its width either side (the very outline
    its geofence uses) and a polygon site its water outline; either way the corridor
    fence is the geofence's outline and altitude band.
    """
    ring = np.vstack([site.corridor_m, site.corridor_m[:1]])  # closed, as the fence is
    corridor = Corridor(fences=(ring,), altitude_band_m=site.altitude_band_m)
    if site.centreline_m is not None:
        n = len(site.centreline_m)
        # ``buffer_polyline`` returns the left edge, then the right edge reversed.
        left, right = site.corridor_m[:n], site.corridor_m[n:][::-1]
        main = WaterBody(site.centreline_m, left, right)
        return RiverGeometry(main=main, corridor=corridor, label=site.name)
    return RiverGeometry(
        main=None, corridor=corridor, label=site.name, water_polygons=(site.corridor_m,)
    )
