"""Veto mode over the WebSocket: a countdown stop or a decision that arrives after its step
flew (the page lags the server at short windows) is never refused for being late; the
step open when it arrives waits for the overseer, who is told which step and its
proposal; a late override is never applied to that step."""

from __future__ import annotations

import pytest

from tests.server.conftest import SortieSocket

pytestmark = pytest.mark.timeout(120)

WINDOW_S = 0.2  # the smallest window the API allows
HOLD_TIMEOUT = "decision timeout"


def start_veto_sortie(server, token: str, open_socket, river_seed: int) -> tuple[int, SortieSocket]:
    body = {
        "preset": "easy",
        "river_seed": river_seed,
        "mode": "veto",
        "veto_window_s": WINDOW_S,
        "decision_timeout_s": 1,  # a stopped step holds after 1 s: proof that it waited
    }
    with server.client(token) as c:
        sid = c.post("/api/sorties", json=body).json()["id"]
        ws = open_socket(sid, token)
        ws.next("hello")
        assert c.post(f"/api/sorties/{sid}/start").status_code == 200
    return sid, ws


def flown_by_countdown(ws: SortieSocket, t: int) -> dict:
    step = ws.next("step", where=lambda m: m["t"] == t)
    assert step["decision_source"] == "timeout"  # nobody acted: the window ran out
    return step


def waiting_step(ws: SortieSocket) -> tuple[int, dict]:
    """The step a stop made wait, and its proposal as the viewers were told: the
    ``countdown_stopped`` message names it, or (a stop between two steps) names none and
    the next proposal comes already stopped."""
    between_steps = False
    while True:
        message = ws.next_any("countdown_stopped", "proposal")
        if message["type"] == "countdown_stopped":
            if message["t"] is None:
                between_steps = True
                continue
            proposal = message["proposal"]
            assert proposal["t"] == message["t"] and proposal["countdown_stopped"] is True
            assert proposal["countdown_ms"] is None
            return message["t"], proposal
        if between_steps:
            assert message["countdown_stopped"] is True, "the step after the stop counted down"
            assert message["countdown_ms"] is None
            return message["t"], message


def held_without_flying(ws: SortieSocket, t: int) -> None:
    """Step ``t`` waited the decision timeout and held; it never flew on its own."""
    while True:
        message = ws.next_any("hold", "step", timeout=15)
        assert not (message["type"] == "step" and message["t"] >= t), f"{message} after the stop"
        if message["type"] == "hold" and message["t"] == t:
            assert message["reason"] == HOLD_TIMEOUT
            return


def test_a_late_countdown_stop_stops_the_open_step(server, tokens, open_socket):
    sid, ws = start_veto_sortie(server, tokens.overseer, open_socket, river_seed=21)
    flown_by_countdown(ws, 0)
    ws.send(type="countdown_stop", t=0)  # the page still showed step 0
    stopped, proposal = waiting_step(ws)
    assert stopped >= 1
    held_without_flying(ws, stopped)
    # A page that reconnects now sees the step stopped, not a countdown.
    again = open_socket(sid, tokens.overseer)
    resent = again.next("proposal", where=lambda m: m["t"] == stopped)
    assert resent["countdown_stopped"] is True and resent["countdown_ms"] is None
    assert resent["action"] == proposal["action"]
    ws.send(type="decide", t=stopped, action=None)
    step = ws.next("step", where=lambda m: m["t"] == stopped)
    assert step["decision_source"] == "human" and step["executed"] == proposal["action"]
    with server.client(tokens.overseer) as c:
        c.post(f"/api/sorties/{sid}/stop")
        steps = c.get(f"/api/sorties/{sid}/steps").json()["items"]
    sources = [s["decision_source"] for s in steps]
    assert sources[: stopped + 1] == ["timeout"] * stopped + ["human"]
    # The step after the decision opens its own veto window, which may run out before the
    # stop arrives (a loaded machine): such a step flies by timeout, as veto mode says.
    assert set(sources[stopped + 1 :]) <= {"timeout"}


def test_a_late_override_is_refused_not_applied_and_the_open_step_waits(
    server, tokens, open_socket
):
    sid, ws = start_veto_sortie(server, tokens.overseer, open_socket, river_seed=22)
    flown_by_countdown(ws, 0)
    ws.send(type="decide", t=0, action=[1, 0, 1, 1])  # an override for the step that flew
    refused = ws.next("error", where=lambda m: m.get("t") == 0)
    assert refused["code"] == 409 and refused["countdown_stopped"] is True
    assert "not applied" in refused["detail"]
    stopped, proposal = waiting_step(ws)
    assert refused["waiting_t"] in (stopped, None)  # None: it came between two steps
    held_without_flying(ws, stopped)
    ws.send(type="decide", t=stopped, action=None)  # decided on what the page shows now
    step = ws.next("step", where=lambda m: m["t"] == stopped)
    assert step["intervened"] is False and step["executed"] == proposal["action"]
    with server.client(tokens.overseer) as c:
        c.post(f"/api/sorties/{sid}/stop")
        steps = c.get(f"/api/sorties/{sid}/steps").json()["items"]
    assert not any(s["intervened"] for s in steps)  # the late override reached no step


def test_a_late_rest_decision_also_stops_the_countdown(server, tokens, open_socket):
    sid, ws = start_veto_sortie(server, tokens.overseer, open_socket, river_seed=23)
    flown_by_countdown(ws, 0)
    with server.client(tokens.overseer) as c:
        late = c.post(f"/api/sorties/{sid}/decisions", json={"t": 0, "action": [1, 0, 1, 1]})
        assert late.status_code == 409 and "not applied" in late.json()["detail"]
        stopped, _ = waiting_step(ws)
        held_without_flying(ws, stopped)
        c.post(f"/api/sorties/{sid}/stop")


def test_a_countdown_stop_may_omit_t_but_not_send_a_bad_one(server, tokens, open_socket):
    sid, ws = start_veto_sortie(server, tokens.overseer, open_socket, river_seed=24)
    ws.send(type="countdown_stop", t="soon")
    assert ws.next("error")["code"] == 422
    ws.send(type="countdown_stop")
    stopped, _ = waiting_step(ws)
    held_without_flying(ws, stopped)
    with server.client(tokens.overseer) as c:
        c.post(f"/api/sorties/{sid}/stop")
