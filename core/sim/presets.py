"""River difficulty presets: how long, how wide, how bendy, how many distractors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from core.sim.errors import UnknownPresetError


@dataclass(frozen=True)
class RiverPreset:
    """Parameters of the procedural river generator for one difficulty level."""

    name: str
    length_m: float  # centre-line arc length
    width_range_m: tuple[float, float]  # the local width stays inside this range
    bend_amplitude_rad: float  # total heading swing of the bends around the mean course
    bend_wavelength_m: tuple[float, float]  # range of the bend wavelengths
    n_tributaries: int
    n_bridges: int
    deck_bottom_range_m: tuple[float, float]  # height of the deck's underside
    deck_thickness_m: float


PRESETS: Final[dict[str, RiverPreset]] = {
    "easy": RiverPreset(
        name="easy",
        length_m=400.0,
        width_range_m=(20.0, 30.0),
        bend_amplitude_rad=0.45,
        bend_wavelength_m=(160.0, 320.0),
        n_tributaries=1,
        n_bridges=1,
        deck_bottom_range_m=(9.0, 11.0),
        deck_thickness_m=2.0,
    ),
    "medium": RiverPreset(
        name="medium",
        length_m=600.0,
        width_range_m=(14.0, 26.0),
        bend_amplitude_rad=0.8,
        bend_wavelength_m=(110.0, 240.0),
        n_tributaries=1,
        n_bridges=2,
        deck_bottom_range_m=(6.0, 10.0),
        deck_thickness_m=2.5,
    ),
    "hard": RiverPreset(
        name="hard",
        length_m=800.0,
        width_range_m=(10.0, 18.0),
        bend_amplitude_rad=1.1,
        bend_wavelength_m=(80.0, 170.0),
        n_tributaries=2,
        n_bridges=3,
        deck_bottom_range_m=(5.0, 9.0),
        deck_thickness_m=3.0,
    ),
}


def get_preset(name: str) -> RiverPreset:
    """The preset called ``name``, or ``UnknownPresetError`` listing the known ones."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        known = ", ".join(PRESETS)
        raise UnknownPresetError(f"unknown river preset {name!r}; choose one of: {known}") from None
