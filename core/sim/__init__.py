"""The river simulator: procedural rivers, drone kinematics, FPV rendering, RiverEnv.

Importing this package registers the Gymnasium id ``spar/River-v0``.

- ``make_river(preset, seed) -> River``: centre-line spline, widths, banks, tributaries,
  bridges, reward segments and the rasters the camera looks up (``river.py``, drawn by
  ``river_generation.py``).
- ``RiverEnv`` / ``RiverConfig``: the environment and its settings (``env.py``,
  ``config.py``); ``InitialCondition`` for starts and ``reset_env`` to start from one
  (a seeded random IC or a given one), ``SimSnapshot`` for ``snapshot()`` / ``restore()``.
- ``scripted_pilot.ScriptedPilot``: a river-centring controller on the patch grid;
  ``episode_media`` pictures an episode (``spar sim``; the flight is
  ``core.runner.fly_episode``'s, its recording ``core.learn.demo_flight``'s).
"""

from __future__ import annotations

import gymnasium as gym

from core.sim.config import RiverConfig
from core.sim.env import RiverEnv
from core.sim.errors import (
    EpisodeStateError,
    InvalidInitialConditionError,
    InvalidSeedError,
    ResetChoiceError,
    SimConfigError,
    UnknownPresetError,
)
from core.sim.initial_conditions import InitialCondition, reset_env
from core.sim.kinematics import Pose
from core.sim.presets import PRESETS, RiverPreset
from core.sim.river import Bridge, River, Tributary
from core.sim.river_generation import make_river
from core.sim.snapshot import SimSnapshot

ENV_ID = "spar/River-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="core.sim.env:RiverEnv")

__all__ = [
    "ENV_ID",
    "PRESETS",
    "Bridge",
    "EpisodeStateError",
    "InitialCondition",
    "InvalidInitialConditionError",
    "InvalidSeedError",
    "Pose",
    "ResetChoiceError",
    "River",
    "RiverConfig",
    "RiverEnv",
    "RiverPreset",
    "SimConfigError",
    "SimSnapshot",
    "Tributary",
    "UnknownPresetError",
    "make_river",
    "reset_env",
]
