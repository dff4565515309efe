"""The open-socket registry: refusals are read from memory, revocations reach it."""

from __future__ import annotations

import asyncio
from datetime import timedelta

import pytest

from server.connections import (
    CLOSE_FORBIDDEN,
    CLOSE_UNAUTHENTICATED,
    ConnectionRegistry,
    LiveConnection,
    close_connections,
    recheck_tokens,
)
from storage.errors import AuthError
from storage.models import Role
from storage.models.base import utcnow


class FakeSocket:
    def __init__(self) -> None:
        from starlette.websockets import WebSocketState

        self.application_state = WebSocketState.CONNECTED
        self.closed_with: tuple[int, str] | None = None

    async def close(self, code: int, reason: str) -> None:
        self.closed_with = (code, reason)


async def _scheduled_closes_done() -> None:
    """Return once every socket close already scheduled on the running loop has run.

    ``close_connections`` schedules each close with ``run_coroutine_threadsafe``; one more
    coroutine scheduled the same way starts after them, and each close finishes in its
    first step (the fake socket never waits), so no sleep has to guess how long they take.
    """
    loop = asyncio.get_running_loop()
    await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(asyncio.sleep(0), loop))


def _conn(sha: str, role: Role = Role.OVERSEER, expires_in_s: float = 3600) -> LiveConnection:
    expires = utcnow() + timedelta(seconds=expires_in_s)
    return LiveConnection(FakeSocket(), f"tok-{sha}", sha, 1, role, expires)


def test_a_live_connection_is_refused_once_taken_or_expired():
    fresh, old = _conn("a"), _conn("b", expires_in_s=-1)
    assert fresh.refusal() is None
    code, reason = old.refusal() or (0, "")
    assert code == CLOSE_UNAUTHENTICATED and "expired" in reason
    registry = ConnectionRegistry()
    registry.add(fresh)
    assert registry.take(["a"], CLOSE_UNAUTHENTICATED, "token revoked") == [fresh]
    assert fresh.refusal() == (CLOSE_UNAUTHENTICATED, "token revoked")
    assert len(registry) == 0 and registry.take(["a"], CLOSE_UNAUTHENTICATED, "again") == []


def test_removing_one_of_a_tokens_sockets_keeps_the_other():
    registry = ConnectionRegistry()
    one, two = _conn("a"), _conn("a")
    registry.add(one)
    registry.add(two)
    registry.remove(one)
    assert len(registry) == 1 and registry.tokens() == {"a": "tok-a"}
    registry.remove(two)
    registry.remove(two)  # twice is harmless
    assert len(registry) == 0 and registry.tokens() == {}


def test_close_connections_closes_only_the_named_tokens_sockets():
    async def scenario() -> None:
        registry = ConnectionRegistry()
        a, b = _conn("a"), _conn("b")
        registry.add(a)
        registry.add(b)
        n = close_connections(registry, asyncio.get_running_loop(), ["a"], "logged out")
        await _scheduled_closes_done()
        assert n == 1
        assert a.ws.closed_with == (CLOSE_UNAUTHENTICATED, "logged out")
        assert b.ws.closed_with is None and b.refusal() is None
        assert registry.tokens() == {"b": "tok-b"}

    asyncio.run(scenario())


@pytest.mark.parametrize(
    ("verdict", "code", "words"),
    [
        (AuthError("API token revoked"), CLOSE_UNAUTHENTICATED, "revoked"),
        (Role.ANNOTATOR, CLOSE_FORBIDDEN, "annotator"),
        (Role.ADMIN, None, None),  # promoted: still allowed to watch
    ],
)
def test_the_recheck_closes_what_the_store_now_refuses(verdict, code, words):
    async def scenario() -> None:
        registry = ConnectionRegistry()
        watched, other = _conn("a"), _conn("b")
        registry.add(watched)
        registry.add(other)

        def check(token: str) -> Role:
            if token == "tok-b":
                return Role.OVERSEER
            if isinstance(verdict, Exception):
                raise verdict
            return verdict

        loop = asyncio.get_running_loop()
        closed = await asyncio.to_thread(
            recheck_tokens, registry, loop, check, (Role.OVERSEER, Role.ADMIN)
        )
        await _scheduled_closes_done()
        assert other.refusal() is None and other.ws.closed_with is None
        if code is None:
            assert closed == 0 and watched.refusal() is None
        else:
            assert closed == 1 and watched.ws.closed_with is not None
            assert watched.ws.closed_with[0] == code and words in watched.ws.closed_with[1]

    asyncio.run(scenario())
