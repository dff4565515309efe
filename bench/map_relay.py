"""A stand-in for viser behind the console's relay (``server.map.relay``), to measure
and test the relay alone: ``EchoMap`` answers every frame with the same frame (and, on
``blast:N:SIZE``, sends N frames of SIZE bytes), ``RelayFront`` serves one WebSocket
route that relays to it with the console's own relay under uvicorn, as ``spar serve``
does. A client then talks to the echo either directly or through the front.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import threading
import time
from types import TracebackType

import uvicorn
import websockets.asyncio.client
import websockets.asyncio.server
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute
from starlette.websockets import WebSocket

from server.map.relay import MAX_MAP_MESSAGE_BYTES, Refusal, relay

BLAST = b"blast:"
_QUIET = logging.getLogger("bench.map_relay.echo")
_QUIET.setLevel(logging.CRITICAL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class EchoMap:
    """A WebSocket server on loopback that echoes; ``greeting`` frames go out first."""

    def __init__(self, greeting: tuple[bytes | str, ...] = (), port: int | None = None) -> None:
        self.greeting = greeting
        self.port = port or free_port()
        self.url = f"ws://127.0.0.1:{self.port}/"
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._serve()), daemon=True)

    async def _handle(self, conn: websockets.asyncio.server.ServerConnection) -> None:
        for frame in self.greeting:
            await conn.send(frame)
        async for data in conn:
            if isinstance(data, bytes) and data.startswith(BLAST):
                count, size = (int(x) for x in data[len(BLAST) :].split(b":"))
                payload = os.urandom(size)
                for _ in range(count):
                    await conn.send(payload)
                continue
            await conn.send(data)

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with websockets.asyncio.server.serve(
            self._handle,
            "127.0.0.1",
            self.port,
            max_size=MAX_MAP_MESSAGE_BYTES,
            compression=None,  # as viser's server
            logger=_QUIET,  # a port probe's half-open connection is not an error here
        ):
            self._ready.set()
            await self._stop.wait()

    def __enter__(self) -> EchoMap:
        self._thread.start()
        if not self._ready.wait(10):
            raise RuntimeError("the echo server did not start")
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)


class RelayFront:
    """uvicorn serving ``/relay``: accept, connect to ``upstream_url``, relay until one
    side ends. ``refusal`` (settable) is the session check each frame is held to."""

    def __init__(self, upstream_url: str, port: int | None = None) -> None:
        self.upstream_url = upstream_url
        self.refused: tuple[int, str] | None = None
        self.port = port or free_port()
        self.url = f"ws://127.0.0.1:{self.port}/relay"
        app = Starlette(routes=[WebSocketRoute("/relay", self._endpoint)])
        self._server = uvicorn.Server(
            uvicorn.Config(
                app, host="127.0.0.1", port=self.port, log_level="warning", ws="websockets-sansio"
            )
        )
        self._thread = threading.Thread(target=self._server.run, daemon=True)

    def refusal(self) -> Refusal:
        return lambda: self.refused

    async def _endpoint(self, ws: WebSocket) -> None:
        upstream = await websockets.asyncio.client.connect(
            self.upstream_url, max_size=MAX_MAP_MESSAGE_BYTES, compression=None
        )
        await ws.accept()
        await relay(ws, upstream, self.refusal())

    def __enter__(self) -> RelayFront:
        self._thread.start()
        deadline = time.monotonic() + 30
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the relay front did not start")
            time.sleep(0.02)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._server.should_exit = True
        self._thread.join(30)


def main(argv: list[str] | None = None) -> None:
    """``python -m bench.map_relay echo PORT`` or ``front PORT UPSTREAM_URL``: one of the
    two in a process of its own (the benchmark's paths then share no interpreter lock)."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("role", choices=["echo", "front"])
    parser.add_argument("port", type=int)
    parser.add_argument("upstream", nargs="?")
    args = parser.parse_args(argv)
    server: EchoMap | RelayFront
    if args.role == "echo":
        server = EchoMap(port=args.port)
    else:
        if not args.upstream:
            parser.error("front needs the upstream URL")
        server = RelayFront(args.upstream, port=args.port)
    with server:
        threading.Event().wait()


if __name__ == "__main__":
    main()
