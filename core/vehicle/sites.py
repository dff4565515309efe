"""Real sites from GeoJSON: the river's water (or centre line and width) and a launch point.

A site file is a GeoJSON ``FeatureCollection`` with

- a launch point: a ``Point`` feature whose ``properties.role`` is ``"launch"``;
- the river: either a ``LineString`` centre line with ``properties.width_m`` (the water's
  full width, metres), or a ``Polygon`` of the water (outer ring, holes ignored);
- optionally a top-level ``"name"`` (overridable on the command line).

Coordinates are ``[longitude, latitude(, altitude)]`` in WGS-84 degrees (RFC 7946). The
geometry is projected to a local ENU frame at the launch point (``GeoOrigin``); the
corridor is the polygon, or the centre line buffered by half its width, and becomes the
sortie's geofence (``SiteGeometry.fence()``) and the river drawn on the map. Anything
malformed raises ``SiteFormatError`` with the reason, before anything is stored.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.runner.types import VehiclePose
from core.vehicle.failsafes import PolygonFence
from core.vehicle.geo import CoordinateRangeError, GeoOrigin, check_lat_lon

MAX_SITE_EXTENT_M = 50_000.0  # the tangent-plane projection is centimetre-exact within this
MAX_LAUNCH_DISTANCE_M = 1_000.0  # a launch point farther from the water is a wrong file
WIDTH_RANGE_M = (1.0, 2_000.0)
MAX_FILE_BYTES = 20 * 1024 * 1024
SITE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 _.-]{0,63}$")
DEFAULT_ALTITUDE_BAND_M = (2.0, 60.0)


class SiteFormatError(ValueError):
    """A site file that cannot be used; the message says why."""


@dataclass(frozen=True)
class SiteGeometry:
    """A site in its local ENU frame (metres east, north of the launch point)."""

    name: str
    origin: GeoOrigin  # the launch point
    kind: str  # "centreline" or "polygon"
    corridor_m: np.ndarray  # (N, 2) the water / corridor outline, east-north metres
    centreline_m: np.ndarray | None = None  # (M, 2) when given as a centre line
    width_m: float | None = None
    altitude_band_m: tuple[float, float] = DEFAULT_ALTITUDE_BAND_M

    def fence(self) -> PolygonFence:
        """The geofence of a sortie at this site."""
        return PolygonFence(self.corridor_m, altitude_band_m=self.altitude_band_m)

    def contains(self, pose: VehiclePose) -> bool:
        """Whether ``pose`` is inside the corridor (any altitude in the band)."""
        return self.fence().check(pose) is None

    def to_json(self) -> dict[str, Any]:
        """JSON-ready, as stored beside the data (``from_json`` reads it back)."""
        return {
            "name": self.name,
            "origin": {
                "lat_deg": self.origin.lat_deg,
                "lon_deg": self.origin.lon_deg,
                "alt_m": self.origin.alt_m,
            },
            "kind": self.kind,
            "frame": "ENU metres at origin (x east, y north)",
            "corridor_m": np.round(self.corridor_m, 3).tolist(),
            "centreline_m": None
            if self.centreline_m is None
            else np.round(self.centreline_m, 3).tolist(),
            "width_m": self.width_m,
            "altitude_band_m": list(self.altitude_band_m),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SiteGeometry:
        """Inverse of ``to_json``."""
        o = data["origin"]
        centre = data.get("centreline_m")
        band = data["altitude_band_m"]
        return cls(
            name=str(data["name"]),
            origin=GeoOrigin(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_m"])),
            kind=str(data["kind"]),
            corridor_m=np.asarray(data["corridor_m"], dtype=np.float64),
            centreline_m=None if centre is None else np.asarray(centre, dtype=np.float64),
            width_m=data.get("width_m"),
            altitude_band_m=(float(band[0]), float(band[1])),
        )


def load_site_file(path: Path, *, name: str | None = None) -> SiteGeometry:
    """Read and validate a site GeoJSON file (see the module doc)."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise SiteFormatError(f"cannot read {path}: {exc.strerror}") from None
    if size > MAX_FILE_BYTES:
        raise SiteFormatError(f"{path} is {size} bytes; a site file is at most {MAX_FILE_BYTES}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise SiteFormatError(f"{path} is not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise SiteFormatError(f"{path} is not JSON: {exc.msg} (line {exc.lineno})") from None
    return parse_site(data, name=name)


def parse_site(data: Any, *, name: str | None = None) -> SiteGeometry:
    """Validate a parsed GeoJSON site and project it to ENU at its launch point."""
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise SiteFormatError("a site is a GeoJSON FeatureCollection")
    features = data.get("features")
    if not isinstance(features, list) or not features:
        raise SiteFormatError("the FeatureCollection has no features")
    site_name = name if name is not None else data.get("name")
    if not isinstance(site_name, str) or not SITE_NAME.match(site_name):
        raise SiteFormatError(
            'the site needs a name (top-level "name" or --name): 1-64 letters, digits,'
            f" spaces, '_', '.', '-'; got {site_name!r}"
        )
    launches, rivers = [], []
    for i, feature in enumerate(features):
        geometry = _geometry(feature, i)
        props = feature.get("properties") or {}
        if not isinstance(props, dict):
            raise SiteFormatError(f"feature {i}: properties must be an object")
        kind = geometry["type"]
        if kind == "Point" and props.get("role") == "launch":
            launches.append((i, geometry))
        elif kind in ("LineString", "Polygon"):
            rivers.append((i, geometry, props))
        else:
            raise SiteFormatError(
                f"feature {i}: a {kind} is not part of a site (a launch Point with"
                " role 'launch', a centre-line LineString with width_m, or a water Polygon)"
            )
    if len(launches) != 1:
        raise SiteFormatError(
            f"a site has exactly one launch point (role 'launch'), found {len(launches)}"
        )
    if len(rivers) != 1:
        raise SiteFormatError(
            "a site has exactly one river (a LineString centre line or a Polygon),"
            f" found {len(rivers)}"
        )
    launch_i, launch = launches[0]
    lon, lat, alt = _position(launch["coordinates"], f"feature {launch_i} (launch)")
    origin = GeoOrigin(lat, lon, alt)
    river_i, river, props = rivers[0]
    where = f"feature {river_i} ({river['type']})"
    if river["type"] == "LineString":
        line = _project(origin, _positions(river["coordinates"], where, minimum=2), where)
        width = props.get("width_m")
        lo, hi = WIDTH_RANGE_M
        if (
            isinstance(width, bool)
            or not isinstance(width, int | float)
            or not math.isfinite(width)
        ):
            raise SiteFormatError(
                f"{where}: a centre line needs properties.width_m (metres), got {width!r}"
            )
        if not lo <= width <= hi:
            raise SiteFormatError(f"{where}: width_m {width} is outside [{lo:g}, {hi:g}] m")
        if np.any(np.hypot(*np.diff(line, axis=0).T) < 1e-3):
            raise SiteFormatError(f"{where}: the centre line repeats a point")
        corridor = buffer_polyline(line, float(width) / 2.0)
        site = SiteGeometry(site_name, origin, "centreline", corridor, line, float(width))
    else:
        rings = river["coordinates"]
        if not isinstance(rings, list) or not rings:
            raise SiteFormatError(f"{where}: a Polygon needs at least its outer ring")
        ring = _project(origin, _positions(rings[0], where, minimum=4), where)
        if not np.allclose(ring[0], ring[-1], atol=1e-6):
            raise SiteFormatError(f"{where}: the outer ring is not closed (first != last position)")
        ring = ring[:-1]
        if abs(_signed_area(ring)) < 1.0:
            raise SiteFormatError(f"{where}: the water polygon has no area")
        if _self_intersects(ring):
            raise SiteFormatError(f"{where}: the water polygon crosses itself")
        site = SiteGeometry(site_name, origin, "polygon", ring)
    extent = np.ptp(site.corridor_m, axis=0).max()
    if extent > MAX_SITE_EXTENT_M:
        raise SiteFormatError(
            f"the site spans {extent / 1000:.0f} km; at most {MAX_SITE_EXTENT_M / 1000:.0f} km"
        )
    gap = _distance_to_outline(site, 0.0, 0.0)
    if gap > MAX_LAUNCH_DISTANCE_M:
        raise SiteFormatError(
            f"the launch point is {gap:.0f} m from the water (at most {MAX_LAUNCH_DISTANCE_M:g} m):"
            " is it the right site, or are latitude and longitude swapped?"
        )
    return site


def buffer_polyline(line: np.ndarray, half_width: float) -> np.ndarray:
    """The outline of a polyline widened by ``half_width`` on each side (mitred, capped flat)."""
    d = np.diff(line, axis=0)
    seg_n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.hypot(d[:, 0], d[:, 1])[:, None]
    normals = np.empty_like(line)
    normals[0], normals[-1] = seg_n[0], seg_n[-1]
    if len(line) > 2:
        mid = seg_n[:-1] + seg_n[1:]
        norm = np.hypot(mid[:, 0], mid[:, 1])[:, None]
        # Mitre: scale so each side stays half_width from both segments; capped at 4x on
        # hairpins (a river's bends are wider than its width, so this rarely binds).
        cos_half = np.clip(norm / 2.0, 0.25, 1.0)
        normals[1:-1] = mid / np.maximum(norm, 1e-12) / cos_half
    left = line + normals * half_width
    right = line - normals * half_width
    return np.concatenate([left, right[::-1]], axis=0)


def _geometry(feature: Any, i: int) -> dict[str, Any]:
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        raise SiteFormatError(f"feature {i} is not a GeoJSON Feature")
    geometry = feature.get("geometry")
    if not isinstance(geometry, dict) or not isinstance(geometry.get("type"), str):
        raise SiteFormatError(f"feature {i} has no geometry")
    if "coordinates" not in geometry:
        raise SiteFormatError(f"feature {i}: a {geometry['type']} without coordinates")
    return geometry


def _position(value: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise SiteFormatError(
            f"{where}: a position is [longitude, latitude(, altitude)], got {value!r}"
        )
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise SiteFormatError(f"{where}: coordinates must be numbers, got {value!r}")
    lon, lat = float(value[0]), float(value[1])
    alt = float(value[2]) if len(value) == 3 else 0.0
    try:
        check_lat_lon(lat, lon)
    except CoordinateRangeError as exc:
        raise SiteFormatError(f"{where}: {exc}") from None
    if not -500.0 <= alt <= 9000.0:
        raise SiteFormatError(f"{where}: altitude {alt} m is out of range")
    return lon, lat, alt


def _positions(value: Any, where: str, *, minimum: int) -> list[tuple[float, float, float]]:
    if not isinstance(value, list) or len(value) < minimum:
        raise SiteFormatError(f"{where}: needs at least {minimum} positions")
    return [_position(v, where) for v in value]


def _project(
    origin: GeoOrigin, positions: list[tuple[float, float, float]], where: str
) -> np.ndarray:
    try:
        return np.array([origin.to_enu(lat, lon) for lon, lat, _ in positions], dtype=np.float64)
    except CoordinateRangeError as exc:
        raise SiteFormatError(f"{where}: {exc}") from None


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _self_intersects(ring: np.ndarray) -> bool:
    """Whether two non-adjacent edges of a closed ring cross (O(n^2), rings are small)."""
    n = len(ring)
    a, b = ring, np.roll(ring, -1, axis=0)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through the closing vertex
            if _segments_cross(a[i], b[i], a[j], b[j]):
                return True
    return False


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2, d3, d4 = orient(r, s, p), orient(r, s, q), orient(p, q, r), orient(p, q, s)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _distance_to_outline(site: SiteGeometry, east: float, north: float) -> float:
    """0 inside the corridor, else the distance to its outline."""
    if site.fence().contains(east, north):
        return 0.0
    a = site.corridor_m
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(
        ((east - a[:, 0]) * ab[:, 0] + (north - a[:, 1]) * ab[:, 1])
        / np.maximum((ab**2).sum(1), 1e-12),
        0,
        1,
    )
    px, py = a[:, 0] + t * ab[:, 0], a[:, 1] + t * ab[:, 1]
    return float(np.min(np.hypot(px - east, py - north)))
