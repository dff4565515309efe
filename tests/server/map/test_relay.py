"""The relay passes frames both ways byte for byte (binary stays binary, text stays
text, every frame-length encoding of RFC 6455 crossed), and a session refused meanwhile
closes the viewer's socket with its code at its next frame."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from bench.map_relay import EchoMap, RelayFront

pytestmark = pytest.mark.timeout(60)

GREETING = (os.urandom(1 << 20), "text from the map", b"")
# 7-bit, 16-bit and 64-bit payload lengths, each side of every boundary.
SIZES = [0, 1, 125, 126, 127, 65535, 65536, 65537, 200_000, 256 * 1024]


@pytest.fixture(scope="module")
def front() -> Iterator[RelayFront]:
    with EchoMap(GREETING) as echo, RelayFront(echo.url) as relay_front:
        yield relay_front


def _open(front: RelayFront) -> ClientConnection:
    return connect(front.url, max_size=None, open_timeout=10)


def test_frames_cross_the_relay_both_ways_unchanged(front: RelayFront):
    with _open(front) as ws:
        for frame in GREETING:  # map -> viewer, as sent, text as text
            assert ws.recv(timeout=10) == frame
        for size in SIZES:  # viewer -> map -> viewer
            frame = os.urandom(size)
            ws.send(frame)
            echoed = ws.recv(timeout=10)
            assert isinstance(echoed, bytes) and echoed == frame, size


def test_a_stream_from_the_map_arrives_whole_and_in_order(front: RelayFront):
    with _open(front) as ws:
        for _ in GREETING:
            ws.recv(timeout=10)
        ws.send(b"blast:50:70000")
        frames = [ws.recv(timeout=10) for _ in range(50)]
        assert all(len(f) == 70000 for f in frames)
        assert all(isinstance(f, bytes) for f in frames)
        assert len(set(frames)) == 1  # the same payload, none cut or mixed


def test_a_refused_session_closes_the_viewer_at_its_next_frame(front: RelayFront):
    with _open(front) as ws:
        for _ in GREETING:
            ws.recv(timeout=10)
        front.refused = (4401, "logged out")
        try:
            ws.send(b"one more")
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
        finally:
            front.refused = None
    assert closed.value.rcvd is not None
    assert (closed.value.rcvd.code, closed.value.rcvd.reason) == (4401, "logged out")
