"""Helpers of the map tests: private ports and viser's server-side scene state."""

from __future__ import annotations

from typing import Any

import numpy as np

from server.map import MapServer
from tests import ports

PORT_RANGE = range(55420, 55440)  # this suite's private ports


def port_is_free(port: int) -> bool:
    """Whether nothing listens on 127.0.0.1:``port``, probed as the map binds."""
    return ports.port_is_free(port, reuse_addr=True)


def free_port() -> int:
    """The first port of the private range nobody listens on."""
    return ports.first_free_port(PORT_RANGE, reuse_addr=True)


def node_names(server: MapServer) -> set[str]:
    """Scene paths viser holds on the server side (what a connecting client replays)."""
    return set(server.viser_server.scene._handle_from_node_name)


def node(server: MapServer, name: str) -> Any:
    """viser's handle of the node ``name``."""
    return server.viser_server.scene._handle_from_node_name[name]


def trajectory(server: MapServer, sortie_id: int | str) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """All trajectory dots of a sortie, over its chunks: points (N, 3) and RGB colours."""
    chunks = server.sortie_scene(sortie_id).trajectory.chunk_names
    dots = [node(server, f"{c}/dots") for c in chunks]
    points = np.concatenate([d.points for d in dots]) if dots else np.zeros((0, 3))
    return points, [tuple(int(v) for v in c) for d in dots for c in d.colors]
