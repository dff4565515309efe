"""Small loops on a short easy river with the shipped novice."""

from __future__ import annotations

import pytest

from core.model import RiverNet
from core.model.novice import load_novice
from core.sim import RiverConfig, RiverEnv


@pytest.fixture(scope="module")
def novice() -> RiverNet:
    return load_novice().net


@pytest.fixture
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="easy", river_seed=4))
