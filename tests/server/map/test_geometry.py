"""What the map draws of a river: banks, corridor, bridges, tributaries, other sites."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim.corridor import limits_from_degrees
from core.sim.river import River
from core.vehicle.geo import GeoOrigin
from core.vehicle.sites import SiteGeometry, buffer_polyline
from server.map import Corridor, GeometryError, RiverGeometry, river_geometry, site_geometry
from server.map.geometry import offset_polyline, thin_indices


def test_banks_are_the_water_edges_of_the_sim_river(medium_river: River) -> None:
    g = river_geometry(medium_river)
    assert g.main is not None
    # Banks lie half a width either side of the centre line, at every drawn sample.
    across = np.linalg.norm(g.main.left_bank - g.main.right_bank, axis=1)
    idx = thin_indices(len(medium_river.centerline), 4)
    np.testing.assert_allclose(across, medium_river.widths[idx], rtol=1e-9)
    np.testing.assert_allclose(g.main.centerline[[0, -1]], medium_river.centerline[[0, -1]])
    # Left is left of the flow: the cross product of tangent and (left - centre) is > 0.
    t = medium_river.tangents[idx]
    d = g.main.left_bank - g.main.centerline
    assert (t[:, 0] * d[:, 1] - t[:, 1] * d[:, 0] > 0).all()


def test_corridor_follows_the_sim_limits(medium_river: River) -> None:
    limits = limits_from_degrees((2.0, 15.0), 90.0, 0.5)
    g = river_geometry(medium_river, limits)
    assert g.main is not None
    assert g.corridor is not None
    assert g.corridor.altitude_band_m == (2.0, 15.0)
    left, right = g.corridor.fences
    lateral = np.linalg.norm(left - right, axis=1)
    water = np.linalg.norm(g.main.left_bank - g.main.right_bank, axis=1)
    np.testing.assert_allclose(lateral, 0.5 * water, rtol=1e-9)


def test_bridges_and_tributaries_come_along(medium_river: River) -> None:
    g = river_geometry(medium_river)
    assert len(g.bridges) == len(medium_river.bridges) == 2
    for drawn, sim in zip(g.bridges, medium_river.bridges, strict=True):
        assert drawn.deck == sim.deck
        assert len(drawn.piers) == 4
    assert len(g.tributaries) == len(medium_river.tributaries) == 1
    trib, sim_trib = g.tributaries[0], medium_river.tributaries[0]
    np.testing.assert_allclose(trib.centerline[0], sim_trib.centerline[0])
    across = np.linalg.norm(trib.left_bank - trib.right_bank, axis=1)
    np.testing.assert_allclose(across[0], sim_trib.widths[0], rtol=1e-6)
    assert g.label == "medium/7"


def test_a_site_from_polylines_is_validated() -> None:
    x = np.linspace(0.0, 100.0, 11)
    centre = np.stack([x, np.zeros_like(x)], axis=1)
    across = np.array([0.0, 5.0])
    left, right = centre + across, centre - across
    g = RiverGeometry.from_polylines(
        centre,
        left,
        right,
        corridor=Corridor((left, right), (1.0, 30.0)),
        tributaries=[(centre[:3], left[:3], right[:3])],
    )
    lo, hi = g.bounds_xy()
    np.testing.assert_allclose(lo, [0.0, -5.0])
    np.testing.assert_allclose(hi, [100.0, 5.0])
    with pytest.raises(GeometryError, match=r"\(N, 2\)"):
        RiverGeometry.from_polylines(centre[:, :1], left, right)
    with pytest.raises(GeometryError, match="N >= 2"):
        RiverGeometry.from_polylines(centre[:1], left[:1], right[:1])
    with pytest.raises(GeometryError, match="non-finite"):
        RiverGeometry.from_polylines(centre, left, np.full_like(right, np.nan))
    with pytest.raises(GeometryError, match="same number"):
        RiverGeometry.from_polylines(centre, left, right[:-1])
    with pytest.raises(GeometryError, match="low < high"):
        Corridor((left, right), (10.0, 10.0))
    with pytest.raises(GeometryError, match="at least one fence"):
        Corridor((), (1.0, 10.0))
    with pytest.raises(GeometryError, match="needs water"):
        RiverGeometry(main=None)
    with pytest.raises(GeometryError, match="at least 3"):
        RiverGeometry(main=None, water_polygons=(centre[:2],))
    with pytest.raises(GeometryError, match="spacing_m"):
        river_geometry(None, spacing_m=0.0)  # type: ignore[arg-type]


def test_offset_polyline_goes_left_of_the_direction() -> None:
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(offset_polyline(line, np.array([1.0, 2.0, -1.0]))[:, 1], [1, 2, -1])
    assert list(thin_indices(10, 4)) == [0, 4, 8, 9]
    assert list(thin_indices(9, 4)) == [0, 4, 8]


def _site(kind: str) -> SiteGeometry:
    origin = GeoOrigin(47.37, 8.54, 400.0)
    if kind == "centreline":
        line = np.array([[0.0, -10.0], [0.0, 200.0], [150.0, 400.0]])
        return SiteGeometry(
            "reach", origin, "centreline", buffer_polyline(line, 10.0), line, 20.0, (2.0, 40.0)
        )
    return SiteGeometry("pond", origin, "polygon", U_RING, altitude_band_m=(2.0, 40.0))


# A U-shaped (concave) water outline: two 20 m wide arms joined at the bottom.
U_RING = np.array(
    [[0.0, 0.0], [100.0, 0.0], [100.0, 200.0], [80.0, 200.0], [80.0, 20.0], [20.0, 20.0],
     [20.0, 200.0], [0.0, 200.0]]
)  # fmt: skip


def test_a_surveyed_centre_line_site_draws_its_geofence() -> None:
    site = _site("centreline")
    g = site_geometry(site)
    assert g.main is not None and g.corridor is not None and g.label == "reach"
    across = np.linalg.norm(g.main.left_bank - g.main.right_bank, axis=1)
    np.testing.assert_allclose(across[[0, -1]], 20.0)  # the straight ends: exactly the width
    (fence,) = g.corridor.fences
    np.testing.assert_allclose(fence[:-1], site.corridor_m)  # the geofence's own outline
    np.testing.assert_allclose(fence[-1], fence[0])  # closed
    assert g.corridor.altitude_band_m == (2.0, 40.0)


def test_a_surveyed_polygon_site_is_water_without_banks_of_a_river() -> None:
    g = site_geometry(_site("polygon"))
    assert g.main is None and len(g.water_polygons) == 1
    lo, hi = g.bounds_xy()
    np.testing.assert_allclose([*lo, *hi], [0.0, 0.0, 100.0, 200.0])
