"""Site GeoJSON: projected to ENU at the launch point, refused with the reason when wrong."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from core.runner import VehiclePose
from core.vehicle.geo import GeoOrigin
from core.vehicle.sites import (
    SiteFormatError,
    SiteGeometry,
    buffer_polyline,
    load_site_file,
    parse_site,
)

ORIGIN = GeoOrigin(47.3977, 8.5456, 410.0)


def lonlat(east: float, north: float) -> list[float]:
    lat, lon = ORIGIN.to_geodetic(east, north)
    return [lon, lat]


def launch(east=0.0, north=0.0):
    coords = [*lonlat(east, north), ORIGIN.alt_m]
    return {
        "type": "Feature",
        "properties": {"role": "launch"},
        "geometry": {"type": "Point", "coordinates": coords},
    }


def centreline_site(width=20.0, points=((0, -10), (0, 200), (150, 400))):
    line = {
        "type": "Feature",
        "properties": {"width_m": width},
        "geometry": {"type": "LineString", "coordinates": [lonlat(e, n) for e, n in points]},
    }
    return {"type": "FeatureCollection", "name": "Limmat reach", "features": [launch(), line]}


def polygon_site(ring=((-10, -10), (10, -10), (10, 300), (-10, 300))):
    coords = [lonlat(e, n) for e, n in ring]
    water = {
        "type": "Feature",
        "properties": {},
        "geometry": {"type": "Polygon", "coordinates": [[*coords, coords[0]]]},
    }
    return {"type": "FeatureCollection", "name": "pond", "features": [launch(), water]}


def test_a_centre_line_with_a_width_becomes_a_corridor_in_enu_at_the_launch_point():
    site = parse_site(centreline_site())
    assert site.kind == "centreline" and site.name == "Limmat reach"
    assert (site.origin.lat_deg, site.origin.lon_deg, site.origin.alt_m) == pytest.approx(
        (ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
    )
    assert site.centreline_m is not None
    np.testing.assert_allclose(site.centreline_m[1], (0.0, 200.0), atol=0.01)
    assert site.contains(VehiclePose(0.0, 100.0, 10.0, 0.0))
    assert site.contains(VehiclePose(9.0, 100.0, 10.0, 0.0))
    assert not site.contains(VehiclePose(11.0, 100.0, 10.0, 0.0))  # half width is 10 m
    assert not site.contains(VehiclePose(0.0, 100.0, 100.0, 0.0))  # above the band
    # Past the bend the corridor follows the line.
    assert site.contains(VehiclePose(75.0, 300.0, 10.0, 0.0))
    assert "outside the site's water polygon" in str(
        site.fence().check(VehiclePose(40.0, 150.0, 10.0, 0.0))
    )


def test_a_water_polygon_is_the_corridor():
    site = parse_site(polygon_site())
    assert site.kind == "polygon" and len(site.corridor_m) == 4
    assert site.contains(VehiclePose(0.0, 150.0, 10.0, 0.0))
    assert not site.contains(VehiclePose(15.0, 150.0, 10.0, 0.0))


def test_the_geometry_round_trips_through_its_json():
    site = parse_site(centreline_site())
    back = SiteGeometry.from_json(json.loads(json.dumps(site.to_json())))
    assert back.name == site.name and back.width_m == 20.0
    np.testing.assert_allclose(back.corridor_m, site.corridor_m, atol=1e-3)


def test_the_buffer_keeps_its_width_around_a_bend():
    line = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
    outline = buffer_polyline(line, 5.0)
    # The mitred corner sits at (-5, 105) / (5, 95): 5 m from both legs.
    assert any(np.allclose(p, (-5.0, 105.0)) for p in outline)
    assert any(np.allclose(p, (5.0, 95.0)) for p in outline)


def _with(site, path, value):
    data = copy.deepcopy(site)
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return data


BAD = [
    ({"type": "Feature"}, "FeatureCollection"),
    (_with(centreline_site(), ["features"], []), "no features"),
    (_with(centreline_site(), ["name"], "../etc"), "needs a name"),
    (_with(centreline_site(), ["features", 1, "properties", "width_m"], None), "width_m"),
    (_with(centreline_site(), ["features", 1, "properties", "width_m"], 0.1), "outside"),
    (
        _with(centreline_site(), ["features", 1, "geometry", "coordinates"], [[8.5, 47.3]]),
        "at least 2",
    ),
    (
        _with(centreline_site(), ["features", 1, "geometry", "coordinates", 0], [8.5, 95.0]),
        "latitude 95",
    ),
    (
        _with(centreline_site(), ["features", 1, "geometry", "coordinates", 0], [190.0, 47.0]),
        "longitude 190",
    ),
    (
        _with(centreline_site(), ["features", 1, "geometry", "coordinates", 0], ["8.5", 47.0]),
        "numbers",
    ),
    (
        _with(centreline_site(), ["features", 1, "geometry", "type"], "MultiPoint"),
        "not part of a site",
    ),
    (_with(centreline_site(), ["features", 0, "properties"], {}), "launch"),
    (
        _with(centreline_site(), ["features", 0, "geometry", "coordinates"], lonlat(5000, 0)),
        "from the water",
    ),
    (
        _with(polygon_site(), ["features", 1, "geometry", "coordinates"], [[lonlat(0, 0)] * 2]),
        "at least 4",
    ),
    (
        polygon_site(ring=((-10, -10), (10, 300), (10, -10), (-10, 200))),
        "crosses itself",
    ),
    (
        _with(
            polygon_site(),
            ["features", 1, "geometry", "coordinates"],
            [[lonlat(0, 0), lonlat(1, 0), lonlat(1, 1), lonlat(0, 5)]],
        ),
        "not closed",
    ),
]


@pytest.mark.parametrize(("data", "message"), BAD)
def test_a_malformed_site_is_refused_with_the_reason(data, message):
    with pytest.raises(SiteFormatError, match=message):
        parse_site(data)


def test_an_unreadable_or_non_json_file_is_refused(tmp_path):
    with pytest.raises(SiteFormatError, match="cannot read"):
        load_site_file(tmp_path / "missing.geojson")
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(SiteFormatError, match="not JSON"):
        load_site_file(bad)


def test_origin_projection_round_trips():
    lat, lon = ORIGIN.to_geodetic(1234.5, -987.0)
    east, north = ORIGIN.to_enu(lat, lon)
    assert math.isclose(east, 1234.5, abs_tol=1e-6) and math.isclose(north, -987.0, abs_tol=1e-6)
