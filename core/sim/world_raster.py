"""Top-down rasters of a river's ground: water, bank, land, colours and nearest centre-line.

The camera never intersects polygons at run time: it looks ground points up in these
rasters (``cv2.remap``), which is what makes a rendered step cost tens of microseconds.
Row ``r`` / column ``c`` cover world ``y = origin_y + r * cell``, ``x = origin_x + c * cell``
(row 0 is the southern edge).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

LAND, BANK, RIVER, TRIBUTARY = 0, 1, 2, 3
MAP_MARGIN_M = 80.0  # land drawn around the river so near-horizon rays still hit ground
SUN_AZIMUTH_RAD = np.radians(225.0)  # sun in the south-west: shadows fall north-east
SUN_ELEVATION_RAD = np.radians(55.0)
_FIXED_SHIFT = 2  # cv2 fixed-point bits: polygons drawn at quarter-cell precision

# RGB colours of the ground classes.
GRASS_RGB = np.array([78, 116, 54], dtype=np.float32)
FIELD_RGB = np.array([128, 132, 66], dtype=np.float32)
BANK_RGB = np.array([160, 142, 106], dtype=np.float32)
DEEP_WATER_RGB = np.array([36, 78, 108], dtype=np.float32)
SHALLOW_WATER_RGB = np.array([70, 118, 128], dtype=np.float32)
GLINT_RGB = np.array([215, 228, 238], dtype=np.float32)


@dataclass(frozen=True, eq=False)
class WorldRaster:
    """Per-river lookup images shared by the renderer and the corridor checks."""

    origin: tuple[float, float]  # world (x, y) of cell (0, 0)'s corner
    cell_m: float
    labels: np.ndarray  # (H, W) uint8: LAND / BANK / RIVER / TRIBUTARY
    water: np.ndarray  # (H, W) uint8, 1 on any water (what a segmenter calls water)
    color: np.ndarray  # (H, W, 3) uint8 RGB ground texture
    nearest_index: np.ndarray  # (H, W) int32, nearest main centre-line sample

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the rasters."""
        return (int(self.labels.shape[0]), int(self.labels.shape[1]))


def _fixed(points_cells: np.ndarray) -> np.ndarray:
    return np.round(points_cells * (1 << _FIXED_SHIFT)).astype(np.int32)


def _strip_polygon(centerline: np.ndarray, headings: np.ndarray, widths: np.ndarray) -> np.ndarray:
    normals = np.stack([-np.sin(headings), np.cos(headings)], axis=1)
    left = centerline + normals * (widths[:, None] / 2)
    right = centerline - normals * (widths[:, None] / 2)
    return np.concatenate([left, right[::-1]], axis=0)


def _polyline_headings(pts: np.ndarray) -> np.ndarray:
    d = np.gradient(pts, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale_cells: int) -> np.ndarray:
    """Zero-mean, unit-ish noise with features about ``scale_cells`` wide."""
    h, w = shape
    small = rng.standard_normal((max(2, h // scale_cells + 2), max(2, w // scale_cells + 2)))
    big = cv2.resize(small.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    return big


def build_world_raster(
    *,
    rng: np.random.Generator,
    centerline: np.ndarray,
    headings: np.ndarray,
    widths: np.ndarray,
    tributaries: Sequence[tuple[np.ndarray, np.ndarray]],
    bridges: Sequence[tuple[np.ndarray, float]],
    bank_width_m: float,
    cell_m: float,
) -> WorldRaster:
    """Rasterise the river (and its tributaries, banks, bridge shadows) onto a grid."""
    all_pts = [centerline] + [t[0] for t in tributaries]
    stacked = np.concatenate(all_pts, axis=0)
    lo = stacked.min(axis=0) - MAP_MARGIN_M
    hi = stacked.max(axis=0) + MAP_MARGIN_M
    cols = int(np.ceil((hi[0] - lo[0]) / cell_m))
    rows = int(np.ceil((hi[1] - lo[1]) / cell_m))
    origin = (float(lo[0]), float(lo[1]))

    def cells(xy: np.ndarray) -> np.ndarray:
        return (xy - lo) / cell_m

    labels = np.zeros((rows, cols), dtype=np.uint8)
    trib_mask = np.zeros((rows, cols), dtype=np.uint8)
    for t_pts, t_w in tributaries:
        poly = _strip_polygon(t_pts, _polyline_headings(t_pts), t_w)
        cv2.fillPoly(trib_mask, [_fixed(cells(poly))], 1, lineType=cv2.LINE_8, shift=_FIXED_SHIFT)
    river_mask = np.zeros((rows, cols), dtype=np.uint8)
    poly = _strip_polygon(centerline, headings, widths)
    cv2.fillPoly(river_mask, [_fixed(cells(poly))], 1, lineType=cv2.LINE_8, shift=_FIXED_SHIFT)
    any_water = (river_mask | trib_mask).astype(bool)
    k = 2 * round(bank_width_m / cell_m) + 1
    bank_zone = cv2.dilate(
        any_water.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    )
    labels[bank_zone.astype(bool)] = BANK
    labels[trib_mask.astype(bool)] = TRIBUTARY
    labels[river_mask.astype(bool)] = RIVER
    water = any_water.astype(np.uint8)

    # Nearest main centre-line sample for every cell: a labelled distance transform
    # from the sample pixels (exact enough at half a cell).
    seeds = np.ones((rows, cols), dtype=np.uint8)
    c_cells = np.floor(cells(centerline)).astype(np.int64)
    c_cells[:, 0] = np.clip(c_cells[:, 0], 0, cols - 1)
    c_cells[:, 1] = np.clip(c_cells[:, 1], 0, rows - 1)
    seeds[c_cells[:, 1], c_cells[:, 0]] = 0
    _, raw_labels = cv2.distanceTransformWithLabels(
        seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    # OpenCV's stubs type the labels as `Mat | ndarray` (5.x) or `MatLike` (4.x); they
    # are an int32 image either way, and indexing needs a plain integer ndarray.
    pixel_labels: np.ndarray[tuple[int, int], np.dtype[np.int32]] = np.asarray(
        raw_labels, dtype=np.int32
    )
    lut = np.zeros(int(pixel_labels.max()) + 1, dtype=np.int32)
    lut[pixel_labels[c_cells[:, 1], c_cells[:, 0]]] = np.arange(len(centerline), dtype=np.int32)
    nearest_index = lut[pixel_labels]

    color = _ground_colors(rng, labels, any_water, cell_m)
    _bake_bridge_shadows(color, bridges, lo, cell_m)
    return WorldRaster(
        origin=origin,
        cell_m=float(cell_m),
        labels=labels,
        water=water,
        color=color,
        nearest_index=nearest_index,
    )


def _ground_colors(
    rng: np.random.Generator, labels: np.ndarray, water: np.ndarray, cell_m: float
) -> np.ndarray:
    shape = labels.shape
    per_m = 1.0 / cell_m
    # All noise fields are drawn first and in a fixed order, so the colours (and the
    # generator's later state) depend only on the seed.
    fields = np.clip(_smooth_noise(rng, shape, int(40 * per_m)) * 0.8 + 0.5, 0.0, 1.0)
    grain = _smooth_noise(rng, shape, max(2, int(2 * per_m)))
    swell = _smooth_noise(rng, shape, int(12 * per_m))
    sparkle = _smooth_noise(rng, shape, max(2, int(1.5 * per_m)))

    shade = 1.0 + 0.08 * grain
    out = (GRASS_RGB + (FIELD_RGB - GRASS_RGB) * fields[..., None]) * shade[..., None]

    bank = labels == BANK
    out[bank] = BANK_RGB * (1.0 + 0.10 * grain[bank])[:, None]

    # Water: deeper towards the middle, with slow brightness swells and sun glints
    # (specular sparkles) -- the variation a segmenter has to see through. Computed on
    # the water cells only: they are a small part of the map.
    wet = water.astype(bool)
    depth = cv2.distanceTransform(water.astype(np.uint8), cv2.DIST_L2, 3)[wet] * cell_m
    depth_t = np.clip(depth / 6.0, 0.0, 1.0)[:, None]
    wcol = SHALLOW_WATER_RGB + (DEEP_WATER_RGB - SHALLOW_WATER_RGB) * depth_t
    wcol *= (1.0 + 0.12 * swell[wet])[:, None]
    glint = (np.clip((sparkle[wet] - 1.6) * 1.5, 0.0, 0.85) * (swell[wet] > 0.3))[:, None]
    wcol = wcol * (1 - glint) + GLINT_RGB * glint
    # Tributaries carry more sediment: a browner tint.
    trib = (labels[wet] == TRIBUTARY)[:, None]
    wcol = np.where(trib, wcol * np.array([1.15, 1.0, 0.85], dtype=np.float32), wcol)
    out[wet] = wcol
    return np.clip(out, 0, 255).astype(np.uint8)


def _bake_bridge_shadows(
    color: np.ndarray, bridges: Sequence[tuple[np.ndarray, float]], lo: np.ndarray, cell_m: float
) -> None:
    away = np.array([-np.cos(SUN_AZIMUTH_RAD), -np.sin(SUN_AZIMUTH_RAD)])
    for corners, z_bottom in bridges:
        offset = away * (z_bottom / np.tan(SUN_ELEVATION_RAD))
        shadow = np.zeros(color.shape[:2], dtype=np.uint8)
        poly = _fixed((corners + offset - lo) / cell_m)
        cv2.fillPoly(shadow, [poly], 1, lineType=cv2.LINE_8, shift=_FIXED_SHIFT)
        sel = shadow.astype(bool)
        color[sel] = (color[sel].astype(np.float32) * 0.45).astype(np.uint8)
