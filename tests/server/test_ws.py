"""The WebSocket's promises: revocation closes at once, resume on the current step, and a
slow viewer only ever gets the newest frame."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.sorties.hub import FRAME_RGB_JPEG, SortieHub, Viewer, frame_message
from tests.polling import wait_for
from tests.server.conftest import SortieSocket

pytestmark = pytest.mark.timeout(120)


def test_revoking_a_token_closes_its_socket_at_once(server, tokens):
    token = server.login("olga", "overseer-1")
    with server.client(token) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 8}).json()["id"]
    try:
        with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={token}") as conn:
            assert json.loads(conn.recv(timeout=5))["type"] == "hello"
            with server.client(tokens.admin) as admin:
                olga = next(u for u in admin.get("/api/users").json() if u["username"] == "olga")
                newest = max(
                    t["id"]
                    for t in admin.get(f"/api/users/{olga['id']}/tokens").json()
                    if t["revoked_at"] is None
                )
                assert admin.delete(f"/api/tokens/{newest}").status_code == 204
            started = time.monotonic()
            with pytest.raises(ConnectionClosed) as info:
                while True:
                    conn.recv(timeout=5)
            assert info.value.rcvd is not None and info.value.rcvd.code == 4401
            assert time.monotonic() - started < 3
    finally:
        with server.client(tokens.overseer) as c:
            c.post(f"/api/sorties/{sid}/stop")


def test_a_dropped_connection_resumes_on_the_current_step(server, tokens):
    with server.client(tokens.overseer) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 8}).json()["id"]
        url = f"{server.ws_url}/api/sorties/{sid}/ws?token={tokens.overseer}"
        with connect(url) as conn:
            ws = SortieSocket(conn)
            c.post(f"/api/sorties/{sid}/start")
            first = ws.next("proposal", where=lambda m: m["t"] == 0)
        # Gone mid-step (the step holds: nobody is connected); back again.
        with connect(url) as conn:
            ws = SortieSocket(conn)
            again = ws.next("proposal", where=lambda m: m["t"] == 0)
            assert again["action"] == first["action"]  # the same proposal, not a new sample

            def jpeg_received() -> bool:
                with contextlib.suppress(TimeoutError):  # reading is what stores the frames
                    ws.next("never", timeout=0.5)
                return any(f[0] == FRAME_RGB_JPEG for f in ws.frames)

            wait_for(jpeg_received, 10, "the open step's JPEG after the reconnect")
            assert any(f[0] == FRAME_RGB_JPEG and f[1:5] == b"\0\0\0\0" for f in ws.frames)
            ws.send(type="decide", t=0, action=None)
            assert ws.next("step", where=lambda m: m["t"] == 0)["executed"] == first["action"]
        c.post(f"/api/sorties/{sid}/stop")
        assert c.get(f"/api/sorties/{sid}/steps").json()["total"] == 1


def test_a_slow_viewer_gets_the_newest_frame_and_holds_nobody_up():
    async def scenario() -> None:
        hub = SortieHub(asyncio.get_running_loop())
        slow, fast = Viewer(lambda: []), Viewer(lambda: [])
        hub.add(slow)
        hub.add(fast)
        received: list[bytes] = []

        async def fast_reader() -> None:
            while len(received) < 50:
                _, frames = await fast.next_batch()
                received.extend(frames)

        reader = asyncio.create_task(fast_reader())
        for t in range(50):
            hub.publish_frame(FRAME_RGB_JPEG, t, b"jpeg-%d" % t)
            await asyncio.sleep(0)  # let the event loop deliver, as between two real frames
        await asyncio.wait_for(reader, 5)
        assert received == [frame_message(FRAME_RGB_JPEG, t, b"jpeg-%d" % t) for t in range(50)]
        texts, frames = await slow.next_batch()  # the slow one finally reads: one frame
        assert texts == [] and frames == [frame_message(FRAME_RGB_JPEG, 49, b"jpeg-49")]
        assert slow.dropped_frames == 49

    asyncio.run(scenario())


async def _scheduled_deliveries_done() -> None:
    """Return once every delivery the hub has scheduled on the running loop has run: the
    hub schedules them with ``call_soon_threadsafe``, whose callbacks run in order."""
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    loop.call_soon_threadsafe(done.set_result, None)
    await done


def test_a_viewer_far_behind_is_resynced_not_buffered_forever():
    async def scenario() -> None:
        hub = SortieHub(asyncio.get_running_loop())
        viewer = Viewer(lambda: [{"type": "state", "state": "running"}])
        hub.add(viewer)
        for i in range(1000):
            hub.publish_json({"type": "step", "t": i})
        await _scheduled_deliveries_done()
        texts, _ = await viewer.next_batch()
        assert len(texts) <= 300
        assert json.loads(texts[-1]) == {"type": "step", "t": 999}
        assert any(json.loads(t)["type"] == "state" for t in texts)

    asyncio.run(scenario())


def _newest_token_id(server, admin_token: str, username: str) -> int:
    with server.client(admin_token) as admin:
        user = next(u for u in admin.get("/api/users").json() if u["username"] == username)
        return max(
            t["id"]
            for t in admin.get(f"/api/users/{user['id']}/tokens").json()
            if t["revoked_at"] is None
        )


def _closed_code(conn) -> int:
    with pytest.raises(ConnectionClosed) as info:
        while True:
            conn.recv(timeout=5)
    assert info.value.rcvd is not None
    return info.value.rcvd.code


def test_a_token_revoked_from_the_cli_closes_its_socket_within_the_recheck(server, tokens):
    # The CLI writes to the store behind the server's back: the server's re-check of open
    # sockets' tokens (token_recheck_s, 0.5 s) is what closes it.
    from typer.testing import CliRunner

    from server.cli.users_command import users_app

    token = server.login("olga", "overseer-1")
    token_id = _newest_token_id(server, tokens.admin, "olga")
    with server.client(token) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 8}).json()["id"]
    try:
        with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={token}") as conn:
            assert json.loads(conn.recv(timeout=5))["type"] == "hello"
            data_dir = str(server.settings.data_dir)
            result = CliRunner().invoke(
                users_app, ["revoke-token", str(token_id), "--data-dir", data_dir]
            )
            assert result.exit_code == 0, result.output
            started = time.monotonic()
            assert _closed_code(conn) == 4401
            assert time.monotonic() - started < 3
        # And it cannot open a new one: accepted, then closed with 4401 at once.
        with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={token}") as conn:
            assert _closed_code(conn) == 4401
    finally:
        with server.client(tokens.overseer) as c:
            c.post(f"/api/sorties/{sid}/stop")


def test_demoting_a_user_closes_their_socket_and_refuses_their_decisions(server, tokens):
    admin = server.login("admin", server.admin_password)
    with server.client(admin) as c:
        r = c.post(
            "/api/users", json={"username": "dora", "role": "overseer", "password": "dora-pw-1"}
        )
        assert r.status_code == 201, r.text
        dora_id = r.json()["id"]
    token = server.login("dora", "dora-pw-1")
    with server.client(token) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 8}).json()["id"]
    try:
        with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={token}") as conn:
            ws = SortieSocket(conn)
            ws.next("hello")
            with server.client(token) as c:
                assert c.post(f"/api/sorties/{sid}/start").status_code == 200
            ws.next("proposal", where=lambda m: m["t"] == 0)
            with server.client(admin) as c:
                r = c.patch(f"/api/users/{dora_id}", json={"role": "annotator"})
                assert r.status_code == 200, r.text
            with contextlib.suppress(ConnectionClosed):
                ws.send(type="decide", t=0, action=None)  # too late: refused in memory
            assert _closed_code(conn) == 4403
        with server.client(admin) as c:
            assert c.get(f"/api/sorties/{sid}/steps").json()["total"] == 0
    finally:
        with server.client(tokens.admin) as c:
            c.post(f"/api/sorties/{sid}/stop")
