"""Drawing a procedural river: centre-line, widths, tributaries, bridges and rasters.

Everything is drawn from one ``numpy`` generator seeded by the river seed, in a fixed
order (centre-line, widths, tributaries, bridges, rasters), so the same (preset, seed)
gives the same river bit for bit.
"""

from __future__ import annotations

import numpy as np

from core.sim.errors import check_seed
from core.sim.presets import RiverPreset, get_preset
from core.sim.river import SAMPLE_SPACING_M, Bridge, River, Tributary
from core.sim.spline import catmull_rom, resample_by_arc_length
from core.sim.world_raster import build_world_raster

BANK_WIDTH_M = 4.0  # strip of sand / mud drawn along every water edge
BRIDGE_BANK_OVERHANG_M = 12.0  # a deck reaches this far past each water edge
MIN_BRIDGE_GAP_M = 70.0
CENTERLINE_KNOTS_PER_BEND = 5  # knots per shortest bend wavelength
WIDTH_KNOT_SPACING_M = 45.0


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
