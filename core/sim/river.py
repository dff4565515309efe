"""Procedural rivers: a bending centre-line with a varying width, banks, tributaries, bridges.

World frame: x east, y north, z up, metres; headings are counter-clockwise from +x.
Everything is drawn from one ``numpy`` generator seeded by the river seed, so the same
(preset, seed) gives the same river bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core.sim.boxes import Box
from core.sim.errors import check_seed
from core.sim.presets import RiverPreset, get_preset
from core.sim.spline import catmull_rom, resample_by_arc_length
from core.sim.world_raster import WorldRaster, build_world_raster

SAMPLE_SPACING_M = 0.5  # centre-line resolution; matches the default raster cell
BANK_WIDTH_M = 4.0  # strip of sand / mud drawn along every water edge
BRIDGE_BANK_OVERHANG_M = 12.0  # a deck reaches this far past each water edge
MIN_BRIDGE_GAP_M = 70.0
CENTERLINE_KNOTS_PER_BEND = 5  # knots per shortest bend wavelength
WIDTH_KNOT_SPACING_M = 45.0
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


def _smooth_series(
    rng: np.random.Generator, s: np.ndarray, wavelengths: tuple[float, float], n_terms: int
) -> np.ndarray:
    """A sum of sinusoids in arc length with random wavelengths/phases, peak-normalised."""
    total = np.zeros_like(s)
    for _ in range(n_terms):
        lam = rng.uniform(*wavelengths)
        phase = rng.uniform(0.0, 2 * np.pi)
        weight = rng.uniform(0.5, 1.0)
        total += weight * np.sin(2 * np.pi * s / lam + phase)
    peak = float(np.max(np.abs(total)))
    return total / peak if peak > 0 else total


def _integrate_heading(headings: np.ndarray, start: np.ndarray, ds: float) -> np.ndarray:
    """Points of a curve of unit speed given its heading at every sample."""
    steps = np.stack([np.cos(headings), np.sin(headings)], axis=1) * ds
    pts = np.empty((len(headings), 2))
    pts[0] = start
    # Trapezoid on the heading keeps the curve symmetric under resampling.
    pts[1:] = start + np.cumsum((steps[1:] + steps[:-1]) / 2, axis=0)
    return pts


def _place_bridges(
    rng: np.random.Generator,
    preset: RiverPreset,
    arc: np.ndarray,
    pts: np.ndarray,
    headings: np.ndarray,
    widths: np.ndarray,
    avoid_s: list[float],
) -> tuple[Bridge, ...]:
    length = float(arc[-1])
    bridges: list[Bridge] = []
    chosen: list[float] = []
    for _ in range(200):
        if len(bridges) == preset.n_bridges:
            break
        s_b = float(rng.uniform(0.15 * length, 0.92 * length))
        if any(abs(s_b - other) < MIN_BRIDGE_GAP_M for other in chosen):
            continue
        if any(abs(s_b - other) < 30.0 for other in avoid_s):
            continue
        i = round(s_b / SAMPLE_SPACING_M)
        bottom = float(rng.uniform(*preset.deck_bottom_range_m))
        bridges.append(
            Bridge(
                s_m=float(arc[i]),
                center=(float(pts[i, 0]), float(pts[i, 1])),
                heading_rad=float(headings[i]),
                half_length_m=float(rng.uniform(3.0, 5.0)),
                half_span_m=float(widths[i] / 2 + BRIDGE_BANK_OVERHANG_M),
                z_bottom_m=bottom,
                z_top_m=bottom + preset.deck_thickness_m,
                water_half_width_m=float(widths[i] / 2),
            )
        )
        chosen.append(s_b)
    return tuple(sorted(bridges, key=lambda b: b.s_m))


def _make_tributaries(
    rng: np.random.Generator,
    preset: RiverPreset,
    arc: np.ndarray,
    pts: np.ndarray,
    headings: np.ndarray,
    widths: np.ndarray,
) -> tuple[Tributary, ...]:
    length = float(arc[-1])
    tributaries: list[Tributary] = []
    lo, hi = 0.25, 0.75
    for k in range(preset.n_tributaries):
        # Spread several tributaries over disjoint stretches of the river.
        span = (hi - lo) / preset.n_tributaries
        s_j = float(rng.uniform(lo + k * span, lo + (k + 1) * span) * length)
        i = round(s_j / SAMPLE_SPACING_M)
        side = 1.0 if rng.random() < 0.5 else -1.0
        # The branch leaves forward-outward, so it looks like a fork ahead of the drone.
        off = side * rng.uniform(np.radians(35), np.radians(65))
        n = int(rng.uniform(90.0, 160.0) / SAMPLE_SPACING_M)
        s_loc = np.arange(n) * SAMPLE_SPACING_M
        wiggle = _smooth_series(rng, s_loc, (60.0, 140.0), 2) * 0.3
        heads = headings[i] + off + wiggle - wiggle[0]
        t_pts = _integrate_heading(heads, pts[i], SAMPLE_SPACING_M)
        base = widths[i] * rng.uniform(0.45, 0.7)
        t_widths = base * (1.0 - 0.4 * s_loc / s_loc[-1])
        tributaries.append(Tributary(junction_s_m=float(arc[i]), centerline=t_pts, widths=t_widths))
    return tuple(tributaries)


def _centerline_spline(rng: np.random.Generator, p: RiverPreset) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line: a Catmull-Rom spline through knots whose chord headings swing around
    a random mean course by at most ``bend_amplitude_rad``.

    With the swing bounded below 90 degrees the river always progresses along its
    course, so it can never cross itself.
    """
    spacing = min(p.bend_wavelength_m) / CENTERLINE_KNOTS_PER_BEND
    n_knots = int(np.ceil(p.length_m / spacing)) + 4  # spare knots: the spline is cut to length
    s_knots = np.arange(n_knots) * spacing
    course = rng.uniform(-np.pi, np.pi)
    chord_heading = course + p.bend_amplitude_rad * _smooth_series(
        rng, s_knots, p.bend_wavelength_m, 3
    )
    chords = np.column_stack([np.cos(chord_heading), np.sin(chord_heading)]) * spacing
    knots = np.vstack([np.zeros(2), np.cumsum(chords, axis=0)])
    dense = catmull_rom(knots, samples_per_segment=max(8, int(spacing / 0.1)))
    return resample_by_arc_length(dense, SAMPLE_SPACING_M, p.length_m)


def _width_spline(rng: np.random.Generator, p: RiverPreset, arc: np.ndarray) -> np.ndarray:
    """Water width along the arc length: a 1-D Catmull-Rom spline through random knots."""
    w_lo, w_hi = p.width_range_m
    n_knots = int(np.ceil(arc[-1] / WIDTH_KNOT_SPACING_M)) + 1
    knots = rng.uniform(w_lo, w_hi, size=(n_knots, 1))
    samples = max(1, round(WIDTH_KNOT_SPACING_M / SAMPLE_SPACING_M))
    curve = catmull_rom(knots, samples_per_segment=samples)[:, 0]
    s_curve = np.arange(len(curve)) * (WIDTH_KNOT_SPACING_M / samples)
    # The spline may overshoot its knots slightly; the preset's range is a hard limit.
    return np.clip(np.interp(arc, s_curve, curve), w_lo, w_hi)


def make_river(
    preset: str | RiverPreset = "medium",
    seed: int = 0,
    *,
    segment_length_m: float = 5.0,
    cell_m: float = 0.5,
) -> River:
    """Generate the river of ``preset`` and ``seed`` with its rasters (deterministic)."""
    p = get_preset(preset) if isinstance(preset, str) else preset
    seed = check_seed("river seed", seed)
    if not segment_length_m > 0:
        raise ValueError(f"segment_length_m must be > 0, got {segment_length_m}")
    if not 0.1 <= cell_m <= 2.0:
        raise ValueError(f"raster cell_m must be in [0.1, 2.0] m, got {cell_m}")
    rng = np.random.default_rng(seed)

    pts, headings = _centerline_spline(rng, p)
    arc = np.arange(len(pts)) * SAMPLE_SPACING_M
    widths = _width_spline(rng, p, arc)

    tributaries = _make_tributaries(rng, p, arc, pts, headings, widths)
    bridges = _place_bridges(
        rng, p, arc, pts, headings, widths, [t.junction_s_m for t in tributaries]
    )
    raster = build_world_raster(
        rng=rng,
        centerline=pts,
        headings=headings,
        widths=widths,
        tributaries=[(t.centerline, t.widths) for t in tributaries],
        bridges=[(b.corners_xy(), b.z_bottom_m) for b in bridges],
        bank_width_m=BANK_WIDTH_M,
        cell_m=cell_m,
    )
    return River(
        preset=p,
        seed=seed,
        centerline=pts,
        arc_length=arc,
        headings=headings,
        widths=widths,
        tributaries=tributaries,
        bridges=bridges,
        segment_length_m=float(segment_length_m),
        raster=raster,
    )
