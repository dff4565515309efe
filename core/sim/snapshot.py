"""A complete, immutable copy of a running episode, for lookahead planners."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.end_reasons import EndReason
from core.sim.initial_conditions import InitialCondition
from core.sim.kinematics import Pose
from core.sim.river import RiverLocation


@dataclass(frozen=True, eq=False)
class SimSnapshot:
    """Everything ``RiverEnv.restore`` needs to continue exactly as the original would.

    The arrays are private copies (or never-mutated renders), so a snapshot stays valid
    however the environment moves on.
    """

    river_key: tuple[str, int, float]  # (preset, river seed, segment length)
    pose: Pose
    step: int
    idle_steps: int
    segments_covered: int
    segment: int
    visited: np.ndarray  # (n_segments,) bool
    end_reason: EndReason | None
    done: bool
    ic: InitialCondition
    np_random_state: Mapping[str, Any]
    noise_state: Mapping[str, Any]
    mask: np.ndarray
    observed: np.ndarray
    deck: np.ndarray
    obs: np.ndarray
    last_effective_action: tuple[int, int, int, int]
    where: RiverLocation | None
    stale: bool = False  # the renders are of the pose before the last ``advance``
