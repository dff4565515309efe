"""Initial conditions: where and how the drone starts an episode, which one a reset picks,
and the one way to reset an env to a seeded random one or to a given one (``reset_env``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from core.sim.errors import InvalidInitialConditionError, ResetChoiceError, SimConfigError
from core.sim.kinematics import Pose, wrap_angle

if TYPE_CHECKING:
    from core.sim.env import RiverEnv
    from core.sim.river import River

_SPAWN_BRIDGE_CLEARANCE_M = 15.0  # never start right under / in front of a deck
SPAWN_DRAWS = 1000  # candidates tried before a random start is declared impossible


@dataclass(frozen=True)
class InitialCondition:
    """A start pose in world metres; ``yaw`` is counter-clockwise from +x in radians."""

    x: float
    y: float
    z: float
    yaw: float

    @property
    def pose(self) -> Pose:
        """The pose this condition starts from."""
        return Pose(float(self.x), float(self.y), float(self.z), wrap_angle(float(self.yaw)))

    @classmethod
    def on_river(
        cls,
        river: River,
        s_m: float,
        *,
        lateral_m: float = 0.0,
        z_m: float = 8.0,
        yaw_offset_deg: float = 0.0,
    ) -> InitialCondition:
        """A start at arc length ``s_m``, ``lateral_m`` left of the centre line, heading
        ``yaw_offset_deg`` from the local downstream tangent."""
        x, y = river.point_at(s_m)
        heading = river.heading_at(s_m)
        x -= lateral_m * math.sin(heading)
        y += lateral_m * math.cos(heading)
        return cls(x=x, y=y, z=float(z_m), yaw=wrap_angle(heading + math.radians(yaw_offset_deg)))


def sample_initial_condition(
    river: River,
    rng: np.random.Generator,
    *,
    altitude_m: tuple[float, float],
    max_yaw_offset_deg: float,
    lateral_fraction: float = 0.5,
    valid: Callable[[InitialCondition], bool] | None = None,
) -> InitialCondition:
    """A random start inside the corridor: along the first 85 % of the river, within
    ``lateral_fraction`` of the half width, clear of bridges, heading near downstream.

    A candidate that ``valid`` refuses is redrawn from the same ``rng``: so a seed whose
    first candidate is valid draws exactly what it drew before the check existed, and a
    seed whose first one is not gets the next valid one of its own stream.
    """
    length = river.length_m
    for _ in range(SPAWN_DRAWS):
        s = float(rng.uniform(0.0, 0.85 * length))
        if any(abs(s - b.s_m) < b.half_length_m + _SPAWN_BRIDGE_CLEARANCE_M for b in river.bridges):
            continue
        half = river.width_at(s) / 2
        lateral = float(rng.uniform(-lateral_fraction, lateral_fraction) * half)
        z = float(rng.uniform(*altitude_m))
        yaw_off = float(rng.uniform(-max_yaw_offset_deg, max_yaw_offset_deg))
        ic = InitialCondition.on_river(river, s, lateral_m=lateral, z_m=z, yaw_offset_deg=yaw_off)
        if valid is None or valid(ic):
            return ic
    raise InvalidInitialConditionError(
        f"no valid random start on {river.preset.name} river {river.seed} in {SPAWN_DRAWS} "
        "draws (clear of bridges and inside the corridor): check the spawn settings"
    )


def reset_env(
    env: RiverEnv,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
    *,
    reset_seed: int | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Reset to a seeded random IC or to a given one (exactly one of the two).

    ``reset_seed`` (only with ``ic``) seeds that reset, i.e. the env's own streams such as
    perception noise; ``ic_seed`` already seeds the reset of a random IC.
    """
    if (ic_seed is None) == (ic is None):
        raise ResetChoiceError("give exactly one of ic_seed (a random IC) or ic (a given IC)")
    if ic is not None:
        return env.reset(seed=reset_seed, options={"ic": ic})
    if reset_seed is not None:
        raise ResetChoiceError("reset_seed goes with ic; ic_seed already seeds the reset")
    return env.reset(seed=ic_seed)


RESET_OPTIONS = frozenset({"ic", "ic_index"})


def pick_initial_condition(
    options: dict[str, Any],
    initial_conditions: Sequence[InitialCondition],
    draw: Callable[[], InitialCondition],
) -> InitialCondition:
    """The start ``RiverEnv.reset`` options ask for: ``{"ic": InitialCondition}``,
    ``{"ic_index": i}`` into ``initial_conditions``, or (no option) a ``draw()``."""
    unknown = sorted(set(options) - RESET_OPTIONS)
    if unknown:
        raise SimConfigError(
            f"unknown reset option(s) {', '.join(unknown)}; use 'ic' or 'ic_index'"
        )
    if "ic" in options and "ic_index" in options:
        raise SimConfigError("give either 'ic' or 'ic_index', not both")
    if "ic" in options:
        ic = options["ic"]
        if not isinstance(ic, InitialCondition):
            raise InvalidInitialConditionError(f"'ic' must be an InitialCondition, got {ic!r}")
        if not all(math.isfinite(v) for v in (ic.x, ic.y, ic.z, ic.yaw)):
            raise InvalidInitialConditionError(f"initial condition has a non-finite value: {ic}")
        return ic
    if "ic_index" in options:
        ics = initial_conditions
        i = options["ic_index"]
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < len(ics):
            raise SimConfigError(
                f"ic_index must be an integer in [0, {len(ics)}) (the config's "
                f"initial_conditions), got {i!r}"
            )
        return ics[int(i)]
    return draw()
