"""Bad input gets a clear 4xx (or a WebSocket close code) and leaves the sortie unharmed."""

from __future__ import annotations

import json

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.server.conftest import SortieSocket

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def flying(server, tokens):
    """A gate-mode sortie started, with its controller's socket; stopped afterwards."""
    with server.client(tokens.overseer) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 5}).json()["id"]
        conn = connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={tokens.overseer}")
        ws = SortieSocket(conn)
        c.post(f"/api/sorties/{sid}/start")
        ws.next("proposal", where=lambda m: m["t"] == 0)
        ws.send(type="decide", t=0, action=None)
        ws.next("step", where=lambda m: m["t"] == 0)
        ws.next("proposal", where=lambda m: m["t"] == 1)
        yield sid, ws, c
        conn.close()
        c.post(f"/api/sorties/{sid}/stop")


def steps_of(client, sid) -> int:
    return int(client.get(f"/api/sorties/{sid}/steps").json()["total"])


@pytest.mark.parametrize(
    "body",
    [
        {"t": 1, "action": [3, 1, 1, 1]},
        {"t": 1, "action": [1, 1, 1]},
        {"t": 1, "action": [1, 1, 1, 1, 1]},
        {"t": 1, "action": ["w", 1, 1, 1]},
        {"t": 1, "action": [1.5, 1, 1, 1]},
        {"t": 1, "action": "forward"},
        {"t": -1},
        {"t": "one"},
        {"action": None},
        {"t": 1, "label": 7},
        {"t": 1, "surprise": True},
        # Never coerced into an override or a step (issue 18): strings, booleans and
        # floats for branches, a string for the step or the label.
        {"t": 1, "action": ["1", "1", "1", "1"]},
        {"t": 1, "action": [True, False, True, False]},
        {"t": 1, "action": [1.0, 0.0, 2.0, 1.0]},
        {"t": "1"},
        {"t": 1.0},
        {"t": True},
        {"t": 1, "label": "0.5"},
        {"t": 1, "label": True},
        {"t": 1, "label": float("nan")},
        {"t": 1, "label": float("inf")},
    ],
)
def test_malformed_decisions_are_422_and_change_nothing(flying, body):
    sid, _ws, c = flying
    # json.dumps, not httpx's encoder: it writes NaN and Infinity, as a careless client does.
    raw = json.dumps(body)
    r = c.post(
        f"/api/sorties/{sid}/decisions", content=raw, headers={"content-type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert isinstance(r.json()["detail"], str) and r.json()["detail"]
    assert steps_of(c, sid) == 1
    assert c.get(f"/api/sorties/{sid}").json()["state"] in ("running", "holding")


@pytest.mark.parametrize(
    "fields",
    [
        {"t": 1, "action": ["1", "1", "1", "1"]},
        {"t": 1, "action": [True, False, True, False]},
        {"t": 1, "action": [1.0, 0.0, 2.0, 1.0]},
        {"t": "1"},
        {"t": 1, "label": "0.5"},
    ],
)
def test_coerced_websocket_decisions_are_refused_too(flying, fields):
    sid, ws, c = flying
    ws.send(type="decide", **fields)
    err = ws.next("error")
    assert err["code"] == 422 and err["detail"], err
    assert steps_of(c, sid) == 1
    ws.send(type="decide", t=1, action=[1, 1, 1, 1])  # the same, typed right, is taken
    assert ws.next("decided")["executed"] == [1, 1, 1, 1]


def test_non_json_and_wrong_content_type(flying):
    sid, _ws, c = flying
    r = c.post(
        f"/api/sorties/{sid}/decisions", content=b"t=1", headers={"content-type": "text/plain"}
    )
    assert r.status_code == 422
    r = c.post(
        f"/api/sorties/{sid}/decisions",
        content=b"{not json",
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 422
    assert steps_of(c, sid) == 1


def test_a_decision_for_a_future_step_is_409(flying):
    sid, _ws, c = flying
    r = c.post(f"/api/sorties/{sid}/decisions", json={"t": 5})
    assert r.status_code == 409 and "step 5" in r.json()["detail"]
    assert steps_of(c, sid) == 1


def test_websocket_bad_messages(flying, server, tokens):
    sid, ws, c = flying
    ws.send(type="decide", t=1, action=[9, 9, 9, 9])
    err = ws.next("error")
    assert err["code"] == 422 and "action" in err["detail"]
    ws.send(type="decide", t=99)
    assert ws.next("error")["code"] == 409
    ws.send(type="fly-to-the-moon")
    assert "unknown message type" in ws.next("error")["detail"]
    ws.conn.send(json.dumps([1, 2, 3]))
    assert ws.next("error")["code"] == 422
    assert steps_of(c, sid) == 1
    for payload, code in (("x" * 5000, 1009), ("{not json", 1003)):
        conn = connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={tokens.overseer}")
        conn.recv(timeout=5)  # hello
        conn.send(payload)
        with pytest.raises(ConnectionClosed) as info:
            while True:
                conn.recv(timeout=5)
        assert info.value.rcvd is not None and info.value.rcvd.code == code
    assert steps_of(c, sid) == 1


def test_unknown_ids_and_odd_path_parameters(server, tokens):
    with server.client(tokens.admin) as c:
        assert c.get("/api/sorties/987654").status_code == 404
        assert c.get("/api/sorties/abc").status_code == 422
        assert c.get("/api/sorties/1.5/steps").status_code == 422
        assert c.get("/api/sorties/987654/steps").status_code == 404
        assert c.get("/api/sorties/987654/steps/0").status_code == 404
        assert c.post("/api/sorties/987654/start").status_code == 404
        assert c.get("/api/frames/not-a-hash").status_code == 422
        assert c.get("/api/frames/" + "a" * 64).status_code == 404
        assert c.get("/api/frames/../../etc/passwd").status_code == 404
        assert (
            c.post(
                "/api/steps/987654/relabels", json={"intervened": False, "reason": "x"}
            ).status_code
            == 404
        )
        assert c.patch("/api/users/987654", json={"role": "admin"}).status_code == 404
        assert c.delete("/api/tokens/987654").status_code == 404


@pytest.mark.parametrize(
    ("query", "status"),
    [
        ("since=yesterday", 422),
        ("limit=0", 422),
        ("limit=100000", 422),
        ("offset=-1", 422),
        ("has_interventions=perhaps", 422),
        ("checkpoint_id=x", 422),
        ("vehicle=%27%20OR%201%3D1%20--", 200),
        ("vehicle=" + "v" * 65, 422),
        ("vehicle=%00%01", 200),
    ],
)
def test_odd_filters(server, tokens, query, status):
    with server.client(tokens.annotator) as c:
        r = c.get(f"/api/sorties?{query}")
    assert r.status_code == status, r.text
    if status == 200:
        assert r.json()["items"] == []


@pytest.mark.parametrize(
    "body",
    [
        {"preset": "volcano"},
        {"river_seed": -1},
        {"mode": "yolo"},
        {"step_hz": 0},
        {"veto_window_s": 100},
        {"checkpoint_id": 0},
        {"checkpoint_id": 424242},
        {"ic_seed": "seven"},
    ],
)
def test_bad_sortie_requests_are_refused_and_nothing_is_created(server, tokens, body):
    with server.client(tokens.overseer) as c:
        before = c.get("/api/sorties").json()["total"]
        r = c.post("/api/sorties", json=body)
        assert r.status_code == 422, r.text
        assert c.get("/api/sorties").json()["total"] == before


def test_bad_users_and_relabels(server, tokens, flying):
    sid, _ws, _c = flying
    with server.client(tokens.admin) as c:
        for body in (
            {"username": "x y", "role": "overseer", "password": "12345678"},
            {"username": "eve", "role": "root", "password": "12345678"},
            {"username": "eve", "role": "overseer", "password": "short"},
            {"username": "", "role": "overseer", "password": "12345678"},
        ):
            assert c.post("/api/users", json=body).status_code == 422, body
        assert (
            c.post(
                "/api/users", json={"username": "olga", "role": "overseer", "password": "12345678"}
            ).status_code
            == 409
        )
        me = c.get("/api/auth/me").json()
        demote = c.patch(f"/api/users/{me['id']}", json={"role": "overseer"})
        assert demote.status_code == 409 and "last" in demote.json()["detail"]
    step_id = _c.get(f"/api/sorties/{sid}/steps").json()["items"][0]["id"]
    with server.client(tokens.annotator) as c:
        bad_relabels: list[dict[str, object]] = [
            {"intervened": True, "reason": "no action given"},
            {"intervened": False, "reason": "   "},
            {"intervened": True, "human_action": [1, 1, 4, 1], "reason": "x"},
            {"intervened": False, "label": 3, "reason": "x"},
            {"intervened": "true", "human_action": [1, 1, 0, 1], "reason": "x"},
            {"intervened": True, "human_action": ["1", "1", "0", "1"], "reason": "x"},
            {"intervened": False, "label": "0.5", "reason": "x"},
            {"intervened": False, "excluded": 1, "reason": "x"},
        ]
        for relabel in bad_relabels:
            assert c.post(f"/api/steps/{step_id}/relabels", json=relabel).status_code == 422, (
                relabel
            )
        assert len(c.get(f"/api/steps/{step_id}/relabels").json()) == 1  # only revision 0
