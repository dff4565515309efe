"""A refused WebSocket is accepted and closed with the code API.md promises (4401, 4403,
4404), never an HTTP 403 handshake: a browser sees only the close code, and the page's
no-retry logic keys on it. The Origin is compared by scheme, host and port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def sortie(server, tokens) -> Iterator[int]:
    with server.client(tokens.overseer) as c:
        sid = int(c.post("/api/sorties", json={"preset": "easy", "river_seed": 3}).json()["id"])
    yield sid
    with server.client(tokens.overseer) as c:
        c.post(f"/api/sorties/{sid}/stop")


def _close_code(url: str, origin: str | None = None) -> int:
    """The code the server closes a socket to ``url`` with (it must open first)."""
    headers = {"Origin": origin} if origin else {}
    with (
        connect(url, additional_headers=headers, open_timeout=10) as ws,
        pytest.raises(ConnectionClosed) as closed,
    ):
        ws.recv(timeout=10)
    assert closed.value.rcvd is not None, "closed without a close frame"
    return closed.value.rcvd.code


def test_each_connect_time_refusal_is_its_close_code(server, tokens, sortie):
    base = f"{server.ws_url}/api/sorties"
    assert _close_code(f"{base}/{sortie}/ws") == 4401  # no token
    assert _close_code(f"{base}/{sortie}/ws?token=spar_not-a-token") == 4401
    assert _close_code(f"{base}/{sortie}/ws?token={tokens.annotator}") == 4403  # role
    for unknown in ("987654", "abc", "9" * 40, "-1"):
        assert _close_code(f"{base}/{unknown}/ws?token={tokens.overseer}") == 4404, unknown
    foreign = "http://evil.example"
    assert _close_code(f"{base}/{sortie}/ws?token={tokens.overseer}", foreign) == 4403


@pytest.mark.parametrize(
    "origin",
    [
        "ftp://{host}",  # the console's host and port, another scheme
        "ws://{host}",
        "http://{hostname}:1",  # another port
        "https://{hostname}:1",
        "null",  # a sandboxed frame or a file
        "http://{hostname}.evil.example:{port}",
    ],
)
def test_an_origin_is_the_consoles_only_with_its_scheme_host_and_port(
    server, tokens, sortie, origin
):
    host = server.url.removeprefix("http://")
    hostname, port = host.split(":")
    bad = origin.format(host=host, hostname=hostname, port=port)
    url = f"{server.ws_url}/api/sorties/{sortie}/ws?token={tokens.overseer}"
    assert _close_code(url, bad) == 4403


@pytest.mark.parametrize("origin", ["http://{host}", "HTTP://{host}", "https://{host}"])
def test_the_consoles_own_origin_opens_the_socket(server, tokens, sortie, origin):
    host = server.url.removeprefix("http://")
    url = f"{server.ws_url}/api/sorties/{sortie}/ws?token={tokens.overseer}"
    with connect(url, additional_headers={"Origin": origin.format(host=host)}) as ws:
        assert '"hello"' in ws.recv(timeout=10)
