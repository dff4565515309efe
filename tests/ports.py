"""Private loopback ports for the tests that listen (consoles, maps, MAVLink, video)."""

from __future__ import annotations

import socket


def port_is_free(port: int, *, udp: bool = False, reuse_addr: bool = False) -> bool:
    """Whether nothing holds 127.0.0.1:``port`` (TCP, or UDP with ``udp``); ``reuse_addr``
    probes as a server that sets SO_REUSEADDR binds (viser's map)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM if udp else socket.SOCK_STREAM) as probe:
        if reuse_addr:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def first_free_port(ports: range, *, reuse_addr: bool = False) -> int:
    """The first TCP port of ``ports`` nobody listens on."""
    for port in ports:
        if port_is_free(port, reuse_addr=reuse_addr):
            return port
    raise RuntimeError(f"no free port in {ports.start}..{ports.stop - 1}")
