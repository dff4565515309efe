"""Helpers of the map tests: private ports and viser's server-side scene state."""

from __future__ import annotations

import socket
from typing import Any

import numpy as np

from server.map import MapServer

PORT_RANGE = range(55420, 55440)  # this suite's private ports


def port_is_free(port: int) -> bool:
    """Whether nothing listens on 127.0.0.1:``port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the map binds
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_port() -> int:
    """The first port of the private range nobody listens on."""
    for port in PORT_RANGE:
        if port_is_free(port):
            return port
    raise RuntimeError(f"no free port in {PORT_RANGE}")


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
