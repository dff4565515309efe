"""Server fixtures: a live console per module, users of each role, a WebSocket client."""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from websockets.sync.client import ClientConnection, connect

from server.embedded import LiveServer, live_server
from tests.server.worker import conftest as worker_fixtures

# The worker tests' store (migrated, the shipped novice active, recorded sorties), for the
# server tests that hot-swap weights into a running sortie (test_online*, test_swap).
pg_cluster = worker_fixtures.pg_cluster
pg_template = worker_fixtures.pg_template
sqlite_template = worker_fixtures.sqlite_template
backend = worker_fixtures.backend
db_url = worker_fixtures.db_url
engine = worker_fixtures.engine
session = worker_fixtures.session
world = worker_fixtures.world
store = worker_fixtures.store

ADMIN_PASSWORD = "admin-pass-1"
PASSWORDS = {
    "admin": ADMIN_PASSWORD,
    "olga": "overseer-1",
    "oscar": "overseer-2",
    "anna": "annotator-1",
}


@dataclass(frozen=True)
class Tokens:
    admin: str
    overseer: str
    overseer2: str
    annotator: str


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with live_server(tmp_path_factory.mktemp("console"), admin_password=ADMIN_PASSWORD) as live:
        yield live


@pytest.fixture(scope="module")
def tokens(server: LiveServer) -> Tokens:
    admin = server.login("admin", ADMIN_PASSWORD)
    with server.client(admin) as c:
        for name, role in (("olga", "overseer"), ("oscar", "overseer"), ("anna", "annotator")):
            r = c.post(
                "/api/users", json={"username": name, "role": role, "password": PASSWORDS[name]}
            )
            assert r.status_code == 201, r.text
    return Tokens(
        admin=admin,
        overseer=server.login("olga", PASSWORDS["olga"]),
        overseer2=server.login("oscar", PASSWORDS["oscar"]),
        annotator=server.login("anna", PASSWORDS["anna"]),
    )


class SortieSocket:
    """A WebSocket client that sorts the server's messages by type."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.frames: list[bytes] = []
        # Messages ``next_each`` read past but did not want; ``next`` reads them first,
        # so a proposal that overtakes the previous step's "decided" is not lost.
        self._skipped: list[dict] = []
        # The last texts received, so that a timeout says what came instead.
        self.recent: deque[str] = deque(maxlen=12)

    def _recv(self, left: float) -> dict | None:
        if self._skipped:
            return self._skipped.pop(0)
        try:
            raw = self.conn.recv(timeout=left)
        except TimeoutError:
            return None
        if isinstance(raw, bytes):
            self.frames.append(raw)
            return None
        self.recent.append(raw[:300])
        return json.loads(raw)

    def _timeout(self, what: str) -> TimeoutError:
        return TimeoutError(f"{what}; the last messages were: {list(self.recent)}")

    def next(self, kind: str, *, timeout: float = 10.0, where=None) -> dict:
        import time

        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timeout(f"no {kind!r} message")
            message = self._recv(left)
            if message is None or message["type"] != kind:
                continue
            if where is None or where(message):
                return message

    def next_any(self, *kinds: str, timeout: float = 10.0) -> dict:
        """The next message of any of ``kinds``, in the order the server sent them."""
        import time

        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timeout(f"no message of {kinds}")
            message = self._recv(left)
            if message is not None and message["type"] in kinds:
                return message

    def next_each(self, *kinds: str, t: int, timeout: float = 10.0) -> dict[str, dict]:
        """The first message of each kind for step ``t``, in whatever order they come
        (a decision's reply and the step it executed race each other)."""
        import time

        deadline = time.monotonic() + timeout
        found: dict[str, dict] = {}
        passed: list[dict] = []
        while len(found) < len(kinds):
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timeout(f"missing {set(kinds) - set(found)} for t={t}")
            message = self._recv(left)
            if message is None:
                continue
            if message["type"] in kinds and message.get("t") == t and message["type"] not in found:
                found[message["type"]] = message
            else:
                passed.append(message)
        self._skipped[:0] = passed
        return found

    def send(self, **message) -> None:
        self.conn.send(json.dumps(message))


@pytest.fixture
def open_socket(server: LiveServer) -> Iterator:
    opened: list[ClientConnection] = []

    def open_(sortie_id: int, token: str) -> SortieSocket:
        conn = connect(f"{server.ws_url}/api/sorties/{sortie_id}/ws?token={token}", open_timeout=10)
        opened.append(conn)
        return SortieSocket(conn)

    yield open_
    for conn in opened:
        conn.close()
