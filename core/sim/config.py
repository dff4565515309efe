"""The simulator's settings: one frozen dataclass, validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from core.actions import ActionSwitches
from core.perception.patchify import MASK_SIZE
from core.sim.errors import SimConfigError, check_seed
from core.sim.initial_conditions import InitialCondition
from core.sim.presets import get_preset


@dataclass(frozen=True)
class RiverConfig:
    """Everything that defines a river episode, recorded with every run."""

    preset: str = "medium"
    river_seed: int = 0
    switches: ActionSwitches = field(default_factory=ActionSwitches)
    max_steps: int = 500
    idle_limit: int = 40  # steps without entering a new segment before Idle
    fov_deg: float = 90.0  # horizontal field of view
    pitch_deg: float = 15.0  # camera looks this far below the nose
    mask_size: int = MASK_SIZE
    display_size: tuple[int, int] = (640, 480)  # (width, height)
    perception_noise: float = 0.0  # severity 0..1 of the corrupted mask the policy sees
    segment_length_m: float = 5.0
    altitude_band_m: tuple[float, float] = (1.0, 20.0)
    spawn_altitude_m: tuple[float, float] = (4.0, 12.0)
    yaw_limit_deg: float = 90.0  # allowed heading error to the local river tangent
    corridor_width_scale: float = 1.0  # lateral limit = scale * local half width
    spawn_yaw_deg: float = 30.0  # random spawn heading within +- this of the tangent
    vertical_step_m: float = 1.0
    yaw_step_deg: float = 15.0
    longitudinal_step_m: float = 1.0
    lateral_step_m: float = 0.5
    raster_cell_m: float = 0.5
    initial_conditions: tuple[InitialCondition, ...] = ()

    def __post_init__(self) -> None:
        # Lists given for the pair / sequence fields become tuples, so a config stays
        # hashable and compares equal to the same config written with tuples.
        for name in ("display_size", "altitude_band_m", "spawn_altitude_m", "initial_conditions"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        get_preset(self.preset)
        check_seed("river_seed", self.river_seed)
        if not isinstance(self.switches, ActionSwitches):
            raise SimConfigError(f"switches must be an ActionSwitches, got {self.switches!r}")
        _positive_int("max_steps", self.max_steps)
        _positive_int("idle_limit", self.idle_limit)
        if self.mask_size != MASK_SIZE:
            raise SimConfigError(
                f"mask_size must be {MASK_SIZE} (the patch rule's input), got {self.mask_size}"
            )
        if len(self.display_size) != 2 or min(self.display_size) < 8:
            raise SimConfigError(
                f"display_size must be (width, height) >= 8, got {self.display_size}"
            )
        _in_range("fov_deg", self.fov_deg, 10.0, 170.0)
        _in_range("pitch_deg", self.pitch_deg, 0.0, 89.0)
        _in_range("perception_noise", self.perception_noise, 0.0, 1.0)
        _in_range("segment_length_m", self.segment_length_m, 0.5, 100.0)
        _in_range("yaw_limit_deg", self.yaw_limit_deg, 1.0, 180.0)
        _in_range("corridor_width_scale", self.corridor_width_scale, 0.1, 5.0)
        _in_range("spawn_yaw_deg", self.spawn_yaw_deg, 0.0, 180.0)
        _in_range("raster_cell_m", self.raster_cell_m, 0.1, 2.0)
        for name in ("vertical_step_m", "yaw_step_deg", "longitudinal_step_m", "lateral_step_m"):
            _in_range(name, getattr(self, name), 1e-3, 100.0)
        lo, hi = self.altitude_band_m
        if not 0.0 < lo < hi:
            raise SimConfigError(
                f"altitude_band_m must be 0 < low < high, got {self.altitude_band_m}"
            )
        s_lo, s_hi = self.spawn_altitude_m
        if not lo <= s_lo <= s_hi <= hi:
            raise SimConfigError(
                f"spawn_altitude_m {self.spawn_altitude_m} must lie inside altitude_band_m "
                f"{self.altitude_band_m}"
            )
        for ic in self.initial_conditions:
            if not isinstance(ic, InitialCondition):
                raise SimConfigError(f"initial_conditions must hold InitialCondition, got {ic!r}")

    @classmethod
    def field_names(cls) -> frozenset[str]:
        """Names accepted as keyword overrides by ``RiverEnv``."""
        return frozenset(f.name for f in fields(cls))


def _positive_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SimConfigError(f"{name} must be a positive integer, got {value!r}")


def _in_range(name: str, value: object, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SimConfigError(f"{name} must be a number, got {value!r}")
    if not lo <= float(value) <= hi:
        raise SimConfigError(f"{name} must be within [{lo}, {hi}], got {value}")
