"""Procedural rivers: deterministic from the seed, with the features the issue asks for."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim import PRESETS, InvalidSeedError, River, UnknownPresetError, make_river
from core.sim.world_raster import BANK, RIVER, TRIBUTARY


def test_same_seed_same_river_bit_for_bit(medium_river: River) -> None:
    again = make_river("medium", 0)
    np.testing.assert_array_equal(again.centerline, medium_river.centerline)
    np.testing.assert_array_equal(again.widths, medium_river.widths)
    np.testing.assert_array_equal(again.raster.labels, medium_river.raster.labels)
    np.testing.assert_array_equal(again.raster.color, medium_river.raster.color)
    np.testing.assert_array_equal(again.raster.nearest_index, medium_river.raster.nearest_index)
    assert again.bridges == medium_river.bridges


def test_other_seed_other_river(medium_river: River) -> None:
    other = make_river("medium", 1)
    assert not np.array_equal(other.centerline, medium_river.centerline)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_preset_features(preset: str) -> None:
    river = make_river(preset, 3)
    p = PRESETS[preset]
    assert river.length_m == pytest.approx(p.length_m)
    assert 300 <= river.length_m <= 1000
    assert river.widths.min() >= 10.0 - 1e-9 and river.widths.max() <= 30.0 + 1e-9
    assert river.widths.max() - river.widths.min() > 3.0  # the width varies
    turn = np.abs(np.diff(river.headings)).sum()
    assert turn > 0.5  # it bends
    assert len(river.tributaries) == p.n_tributaries >= 1
    assert len(river.bridges) == p.n_bridges >= 1
    labels = river.raster.labels
    assert {RIVER, BANK, TRIBUTARY} <= set(np.unique(labels).tolist())
    for bridge in river.bridges:
        assert bridge.z_top_m > bridge.z_bottom_m > 0
        assert bridge.half_span_m > bridge.water_half_width_m  # spans bank to bank
    # Segments of a few metres: tens to a couple hundred per river.
    assert 50 <= river.n_segments <= 200


def test_locate_projects_on_the_centre_line(medium_river: River) -> None:
    s = 123.0
    x, y = medium_river.point_at(s)
    h = medium_river.heading_at(s)
    where = medium_river.locate(x - 3.0 * np.sin(h), y + 3.0 * np.cos(h))
    assert where.s_m == pytest.approx(s, abs=0.6)
    assert where.lateral_m == pytest.approx(3.0, abs=0.1)
    assert medium_river.segment_of(where.s_m) == int(s // medium_river.segment_length_m)


def test_bad_preset_and_seed_are_clear_errors() -> None:
    with pytest.raises(UnknownPresetError, match="unknown river preset 'huge'"):
        make_river("huge", 0)
    with pytest.raises(InvalidSeedError, match=">= 0"):
        make_river("easy", -1)
    with pytest.raises(InvalidSeedError, match="integer"):
        make_river("easy", 1.5)  # type: ignore[arg-type]
    assert issubclass(UnknownPresetError, ValueError) and issubclass(InvalidSeedError, ValueError)
