"""Shared rivers and environment factories for the simulator tests."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from core.sim import River, RiverConfig, RiverEnv, make_river


@pytest.fixture(scope="session")
def medium_river() -> River:
    return make_river("medium", 0)


@pytest.fixture
def make_env(medium_river: River) -> Callable[..., RiverEnv]:
    """Build a medium seed-0 env with config overrides, reusing the generated river."""

    def build(**overrides: Any) -> RiverEnv:
        return RiverEnv(RiverConfig(preset="medium", river_seed=0, **overrides), river=medium_river)

    return build
