"""Two `spar serve` processes on one PostgreSQL store: a sortie flown by one is listed,
driven and watched through the other, and ended by it once its owner is killed."""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.polling import wait_for
from tests.server.served import LEASE_S, Served
from tests.storage import conftest as store_fixtures

pg_cluster = store_fixtures.pg_cluster
pg_template = store_fixtures.pg_template

pytestmark = [pytest.mark.timeout(240), pytest.mark.postgres]


@pytest.fixture
def two_servers(pg_cluster, pg_template, tmp_path: Path) -> Iterator[tuple[Served, Served]]:
    name = f"two_{uuid.uuid4().hex[:10]}"
    url = pg_cluster.create_database(name, template=pg_template)
    a = Served(url, tmp_path / "a")
    try:
        a.wait_ready()  # first: it creates the admin and registers the novice
        b = Served(url, tmp_path / "b")
        try:
            b.wait_ready()
            yield a, b
        finally:
            b.stop()
    finally:
        a.stop()
        pg_cluster.drop_database(name)


def test_a_sortie_on_b_is_flown_through_a_and_ended_by_a_when_b_dies(two_servers):
    a, b = two_servers
    with a.client() as on_a, b.client() as on_b:
        sid = on_b.post("/api/sorties", json={"preset": "easy", "mode": "gate"}).json()["id"]
        owner = on_b.get(f"/api/sorties/{sid}").json()["owner_server"]
        listed = next(s for s in on_a.get("/api/sorties").json()["items"] if s["id"] == sid)
        assert listed["owner_server"] == owner and listed["live"] and listed["state"] == "remote"
        # The live routes answer through A, relayed to the owner.
        seen = on_a.get(f"/api/sorties/{sid}")
        assert seen.status_code == 200 and seen.json()["state"] == "ready"
        assert seen.headers["x-spar-served-by"] == owner
        assert on_a.post(f"/api/sorties/{sid}/start").status_code == 200
        token = on_a.headers["Authorization"].removeprefix("Bearer ")
        ws_url = a.url.replace("http", "ws") + f"/api/sorties/{sid}/ws?token={token}"
        with connect(ws_url, max_size=None) as conn:
            assert json.loads(conn.recv(timeout=10))["type"] == "hello"
            decided = 0
            while decided < 3:
                message = conn.recv(timeout=20)
                if isinstance(message, bytes):
                    continue  # frames pass through as they came
                event = json.loads(message)
                if event["type"] == "proposal":
                    conn.send(json.dumps({"type": "decide", "t": event["t"], "action": None}))
                elif event["type"] == "decided":
                    decided += 1
            steps = on_a.get(f"/api/sorties/{sid}/steps").json()
            assert steps["total"] >= 3
            # Frames stay on B's disk (A has a data directory of its own); A fetches them.
            sha = next(s["rgb_frame"] for s in steps["items"] if s["rgb_frame"])
            assert on_a.get(f"/api/frames/{sha}").status_code == 404
            png = on_a.get(f"/api/frames/{sha}?sortie={sid}")
            assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
            b.stop()  # kill -9: its lease runs out, A ends what it flew
            with pytest.raises(ConnectionClosed):
                while True:
                    conn.recv(timeout=30)
        wait_for(
            # Until its lease runs out, B is still the owner: A answers 502, saying so.
            lambda: on_a.get(f"/api/sorties/{sid}").json().get("state") == "ended",
            LEASE_S * 4 + 10,
            "A to end the dead server's sortie",
            interval_s=0.2,
        )
        ended = on_a.get(f"/api/sorties/{sid}").json()
        assert (
            owner in ended["stop_reason"] and "stopped renewing its lease" in ended["stop_reason"]
        )
