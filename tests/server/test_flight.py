"""Flying a simulated sortie through the API: gate decisions, holds, races, e-stop."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import func, select

from core.actions import ActionSwitches, effective_action
from storage.models import FailsafeEvent, Step
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(120)


def create(server, token, **body) -> dict:
    with server.client(token) as c:
        r = c.post("/api/sorties", json={"preset": "easy", "river_seed": 3, "ic_seed": 1, **body})
        assert r.status_code == 201, r.text
        return r.json()


def post(server, token, path, **body):
    with server.client(token) as c:
        return c.post(path, json=body or None)


def stored_steps(server, sortie_id):
    with server.state.store.sessions() as s:
        return list(s.scalars(select(Step).where(Step.sortie_id == sortie_id).order_by(Step.t)))


def test_gate_mode_executes_exactly_what_the_overseer_decided(server, tokens, open_socket):
    sortie = create(server, tokens.overseer, mode="gate")
    ws = open_socket(sortie["id"], tokens.overseer)
    hello = ws.next("hello")
    assert hello["you_control"] and hello["sortie"]["state"] == "ready"
    assert post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/start").status_code == 200
    overrides = {2: [1, 2, 1, 1], 5: [1, 1, 0, 2], 7: [0, 1, 1, 1]}
    for t in range(10):
        proposal = ws.next("proposal", where=lambda m, t=t: m["t"] == t)
        assert len(proposal["probs"]) == 4 and proposal["mode"] == "gate"
        # What approving flies: the novice's switches (first branch wins, no back).
        assert proposal["flies"] == list(effective_action(proposal["action"], ActionSwitches()))
        ws.send(type="decide", t=t, action=overrides.get(t))
        got = ws.next_each("decided", "step", t=t)
        decided, step = got["decided"], got["step"]
        assert decided["intervened"] == (t in overrides)
        expected = overrides.get(t, proposal["action"])
        assert step["executed"] == expected
    assert any(f[0] == 1 for f in ws.frames) and any(f[0] == 2 for f in ws.frames)
    steps = stored_steps(server, sortie["id"])
    assert len(steps) == 10
    assert [s.t for s in steps if s.intervened] == sorted(overrides)
    assert all(s.decision_source == "human" for s in steps)
    assert all(s.rgb_frame and s.mask_frame and s.checkpoint_id == 1 for s in steps)
    r = post(server, tokens.overseer, f"/api/sorties/{sortie['id']}/stop")
    assert r.json()["state"] == "ended" and r.json()["stop_reason"] == "stopped by olga"
    # Every recorded frame is on disk once the sortie has ended, and decodes.
    with server.client(tokens.annotator) as c:
        for s in steps:
            for sha in (s.rgb_frame, s.mask_frame):
                png = c.get(f"/api/frames/{sha}")
                assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    assert server.state.store.frames.get_rgb(steps[0].rgb_frame).shape == (240, 320, 3)
    assert server.state.store.frames.get_mask(steps[0].mask_frame).shape == (128, 128)


def test_late_duplicate_and_racing_decisions(server, tokens, open_socket):
    sortie = create(server, tokens.overseer, mode="gate")
    sid = sortie["id"]
    ws = open_socket(sid, tokens.overseer)
    post(server, tokens.overseer, f"/api/sorties/{sid}/start")
    ws.next("proposal", where=lambda m: m["t"] == 0)
    # Two requests race for step 0: exactly one wins.
    results: list[int] = []
    barrier = threading.Barrier(2)

    def racer(action):
        barrier.wait()
        results.append(
            post(
                server, tokens.overseer, f"/api/sorties/{sid}/decisions", t=0, action=action
            ).status_code
        )

    threads = [threading.Thread(target=racer, args=(a,)) for a in (None, [1, 2, 1, 1])]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert sorted(results) == [200, 409]
    ws.next("step", where=lambda m: m["t"] == 0)
    late = post(server, tokens.overseer, f"/api/sorties/{sid}/decisions", t=0)
    assert late.status_code == 409 and "step 0" in late.json()["detail"]
    # Another overseer watches but cannot decide.
    other = post(server, tokens.overseer2, f"/api/sorties/{sid}/decisions", t=1)
    assert other.status_code == 409 and "control" in other.json()["detail"]
    taken = post(server, tokens.overseer2, f"/api/sorties/{sid}/control/take")
    assert taken.status_code == 409
    handed = post(server, tokens.overseer, f"/api/sorties/{sid}/control/handover", username="oscar")
    assert handed.json()["controller"] == "oscar"
    assert post(server, tokens.overseer2, f"/api/sorties/{sid}/decisions", t=1).status_code == 200
    assert len(stored_steps(server, sid)) >= 1
    post(server, tokens.overseer2, f"/api/sorties/{sid}/stop")
    assert len(stored_steps(server, sid)) == 2


def test_a_decision_timeout_holds_and_records_the_event(tmp_path, open_socket):
    from server.embedded import live_server
    from tests.server.conftest import ADMIN_PASSWORD

    with live_server(tmp_path, admin_password=ADMIN_PASSWORD, decision_timeout_s=1.0) as live:
        token = live.login("admin", ADMIN_PASSWORD)
        with live.client(token) as c:
            sid = c.post(
                "/api/sorties", json={"preset": "easy", "river_seed": 3, "decision_timeout_s": 1}
            ).json()["id"]
            c.post(f"/api/sorties/{sid}/start")
            from websockets.sync.client import connect

            from tests.server.conftest import SortieSocket

            with connect(f"{live.ws_url}/api/sorties/{sid}/ws?token={token}") as conn:
                ws = SortieSocket(conn)
                hold = ws.next("hold", timeout=10)
                assert hold["t"] == 0 and hold["reason"] == "decision timeout"
                state = ws.next("state", where=lambda m: m["state"] == "holding")
                assert state["reason"] == "decision timeout"
                assert c.get(f"/api/sorties/{sid}").json()["steps"] == 0
                # The held step can still be decided, and the flight goes on.
                assert c.post(f"/api/sorties/{sid}/decisions", json={"t": 0}).status_code == 200
                ws.next("step", where=lambda m: m["t"] == 0)
            with live.state.store.sessions() as s:
                kinds = list(
                    s.scalars(select(FailsafeEvent.detail).where(FailsafeEvent.sortie_id == sid))
                )
            assert {"reason": "decision timeout"} in kinds
            c.post(f"/api/sorties/{sid}/stop")


def test_no_overseer_connected_holds_at_once(server, tokens):
    sortie = create(server, tokens.overseer, mode="gate")
    sid = sortie["id"]
    post(server, tokens.overseer, f"/api/sorties/{sid}/start")

    def state() -> dict:
        with server.client(tokens.overseer) as c:
            return c.get(f"/api/sorties/{sid}").json()

    wait_for(lambda: state()["state"] == "holding", 10, "the sortie to hold")
    got = state()
    assert got["state"] == "holding" and got["steps"] == 0
    post(server, tokens.overseer, f"/api/sorties/{sid}/stop")


def test_estop_holds_until_an_explicit_resume(server, tokens, open_socket):
    sortie = create(server, tokens.overseer, mode="gate")
    sid = sortie["id"]
    ws = open_socket(sid, tokens.overseer)
    post(server, tokens.overseer, f"/api/sorties/{sid}/start")
    ws.next("proposal", where=lambda m: m["t"] == 0)
    ws.send(type="estop")
    ws.next("state", where=lambda m: m["state"] == "estop")
    refused = post(server, tokens.overseer, f"/api/sorties/{sid}/decisions", t=0)
    assert refused.status_code == 409
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/start").status_code == 409
    assert post(server, tokens.overseer, f"/api/sorties/{sid}/resume").json()["state"] == "running"
    ws.next("proposal", where=lambda m: m["t"] == 0)
    ws.send(type="decide", t=0, action=None)
    ws.next("step", where=lambda m: m["t"] == 0)
    with server.state.store.sessions() as s:
        kinds = list(s.scalars(select(FailsafeEvent.kind).where(FailsafeEvent.sortie_id == sid)))
    assert "estop" in kinds
    post(server, tokens.overseer, f"/api/sorties/{sid}/stop")


def test_auto_mode_flies_with_the_scripted_overseer_labelled(server, tokens):
    sortie = create(server, tokens.admin, mode="auto", step_hz=50)
    sid = sortie["id"]
    post(server, tokens.admin, f"/api/sorties/{sid}/start")
    wait_for(lambda: len(stored_steps(server, sid)) >= 20, 30, "20 stored steps", interval_s=0.1)
    post(server, tokens.admin, f"/api/sorties/{sid}/stop")
    steps = stored_steps(server, sid)
    assert len(steps) >= 20
    assert {s.decision_source for s in steps} == {"scripted"}
    with server.state.store.sessions() as s:
        assert s.scalar(select(func.count()).select_from(Step).where(Step.sortie_id == sid)) == len(
            steps
        )
