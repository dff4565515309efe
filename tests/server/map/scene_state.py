"""Helpers of the map tests: private ports and viser's server-side scene state."""

from __future__ import annotations

import socket
from typing import Any

from server.map import MapServer

PORT_RANGE = range(55420, 55440)  # this suite's private ports


def port_is_free(port: int) -> bool:
    """Whether nothing listens on 127.0.0.1:``port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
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
