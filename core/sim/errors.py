"""Errors raised by the river simulator; each says what was wrong with the input."""

from __future__ import annotations

import numpy as np


class SimConfigError(ValueError):
    """A simulator setting that cannot be used (bad range, wrong type, unknown field)."""


class UnknownPresetError(SimConfigError):
    """A river preset name that does not exist."""


class InvalidSeedError(SimConfigError):
    """A seed that is not a non-negative integer."""


class InvalidInitialConditionError(ValueError):
    """An initial condition outside the flight corridor or inside a bridge deck."""


class ResetChoiceError(ValueError):
    """A reset asked for both a random IC and a given one, or for neither (``reset_env``)."""


class EpisodeStateError(RuntimeError):
    """``step`` called before ``reset`` or after the episode ended, or a foreign snapshot."""


def check_seed(name: str, seed: object) -> int:
    """Return ``seed`` as an int, or raise ``InvalidSeedError`` naming ``name``."""
    # bool is an int subclass but never a meaningful seed.
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise InvalidSeedError(f"{name} must be an integer, got {seed!r}")
    value = int(seed)
    if value < 0:
        raise InvalidSeedError(f"{name} must be >= 0, got {value}")
    return value
