"""Fixtures of the map tests: rivers, and a map server on a free private port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from core.sim import make_river
from core.sim.river import River
from server.map import MapServer
from tests.server.map.scene_state import free_port


@pytest.fixture(scope="session")
def medium_river() -> River:
    return make_river("medium", 7)


@pytest.fixture(scope="session")
def easy_river() -> River:
    return make_river("easy", 3)


@pytest.fixture
def map_server() -> Iterator[MapServer]:
    server = MapServer(port=free_port()).start()
    try:
        yield server
    finally:
        server.stop()
