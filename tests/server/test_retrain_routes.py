"""Retraining over HTTP: start a job, follow it, promote the candidate into a live sortie,
roll back; bad input refused (the roles are in test_roles.py's matrix)."""

from __future__ import annotations

import pytest

from server.worker import Worker, WorkerSettings
from tests.polling import wait_for
from tests.server.worker.conftest import SMALL_GATE

pytestmark = pytest.mark.timeout(180)


def call(server, token, method, path, body=None):
    with server.client(token) as c:
        return c.request(method, path, json=body)


def fly_auto(server, token, steps: int = 25, interventions: int = 0, ic_seed: int = 2) -> int:
    """An auto sortie flown until ``steps`` steps and ``interventions`` interventions (or its
    end)."""
    with server.client(token) as c:
        r = c.post(
            "/api/sorties",
            json={
                "preset": "easy",
                "river_seed": 5,
                "ic_seed": ic_seed,
                "mode": "auto",
                "step_hz": 50,
            },
        )
        assert r.status_code == 201, r.text
        sid = int(r.json()["id"])
        c.post(f"/api/sorties/{sid}/start")

        def flown_enough() -> bool:
            now = c.get(f"/api/sorties/{sid}").json()
            if now["state"] == "ended":
                return True
            return now["steps"] >= steps and now["interventions"] >= interventions

        wait_for(flown_enough, 60, f"{steps} steps and {interventions} interventions")
        c.post(f"/api/sorties/{sid}/stop")
    return sid


def fly_for_a_retrain(server, token) -> list[int]:
    """Auto sorties until they hold the worker's intervention floor between them."""
    from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS as FLOOR

    sorties: list[int] = []
    total = 0
    for ic_seed in range(2, 12):
        sorties.append(fly_auto(server, token, interventions=FLOOR - total, ic_seed=ic_seed))
        with server.client(token) as c:
            total += c.get(f"/api/sorties/{sorties[-1]}").json()["interventions"]
        if total >= FLOOR:
            return sorties
    raise AssertionError(f"10 auto sorties held only {total} interventions")


def wait_delivered(server, checkpoint_id: int) -> None:
    swapper = server.state.checkpoint_watcher.swapper
    wait_for(
        lambda: checkpoint_id in [r.checkpoint_id for r in swapper.history],
        10,
        "the promotion to reach the live sorties",
        interval_s=0.01,
    )


def test_bad_retrain_requests_get_422_with_the_reason_and_queue_nothing(server, tokens):
    sid = fly_auto(server, tokens.admin, steps=5)
    before = call(server, tokens.admin, "GET", "/api/jobs").json()
    bad = [
        ({"sortie_ids": [sid], "method": "SPAR-X"}, "unknown method"),
        ({"sortie_ids": [424242]}, "sorties [424242] do not exist"),
        ({"sortie_ids": [sid], "parent_id": 424242}, "checkpoint 424242 does not exist"),
        ({"sortie_ids": [sid], "hyperparams": {"eta": -1}}, "eta must be > 0"),
        ({"sortie_ids": [sid], "hyperparams": {"epochs": "many"}}, "epochs must be a int"),
        ({"sortie_ids": []}, "sortie_ids"),
        ({"sortie_ids": [sid], "colour": "red"}, "colour"),
    ]
    for body, reason in bad:
        r = call(server, tokens.admin, "POST", "/api/jobs", body)
        assert r.status_code == 422 and reason in r.json()["detail"], (body, r.text)
    assert call(server, tokens.admin, "GET", "/api/jobs").json() == before
    queued = call(server, tokens.admin, "POST", "/api/jobs", {"sortie_ids": [sid]}).json()
    cancelled = call(server, tokens.admin, "POST", f"/api/jobs/{queued['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    again = call(server, tokens.admin, "POST", f"/api/jobs/{queued['id']}/cancel")
    assert again.status_code == 409 and "cancelled" in again.json()["detail"]
    assert call(server, tokens.admin, "GET", "/api/jobs/424242").status_code == 404


def test_a_retrained_candidate_is_promoted_into_a_live_sortie_and_rolled_back(
    server, tokens, open_socket
):
    admin = tokens.admin
    trained = fly_for_a_retrain(server, admin)
    body = {"sortie_ids": trained, "method": "SPAR-H", "hyperparams": {"epochs": 3}}
    r = call(server, admin, "POST", "/api/jobs", body)
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["status"] == "queued" and job["method"] == "SPAR-H"
    store = server.state.store
    worker = Worker(store.engine, store.data_dir, WorkerSettings(name="w-http", gate=SMALL_GATE))
    assert worker.run(exit_when_idle=True) == 1
    job = call(server, admin, "GET", f"/api/jobs/{job['id']}").json()
    assert job["status"] == "succeeded" and job["progress"] == 1.0, job
    assert [e["epoch"] for e in job["detail"]["epochs"]] == [1, 2, 3]
    cand_id = job["result_checkpoint_id"]
    cand = call(server, admin, "GET", f"/api/checkpoints/{cand_id}").json()
    active_id = call(server, admin, "GET", "/api/checkpoints/active").json()["id"]
    assert cand["lineage"] == [active_id, cand_id] and cand["trained_on"] == sorted(trained)
    gate = call(server, admin, "GET", f"/api/checkpoints/{cand_id}/gate").json()
    assert gate == cand["gate_report"] and cand["gate_passed"] is gate["passed"]
    lineage = call(server, admin, "GET", f"/api/checkpoints/{cand_id}/lineage").json()
    assert [c["id"] for c in lineage] == [active_id, cand_id]

    with server.client(admin) as c:
        live = c.post(
            "/api/sorties", json={"preset": "easy", "river_seed": 3, "ic_seed": 1, "mode": "gate"}
        ).json()
    ws = open_socket(live["id"], admin)
    call(server, admin, "POST", f"/api/sorties/{live['id']}/start")
    assert ws.next("proposal", where=lambda m: m["t"] == 0)["checkpoint_id"] == active_id

    promote = f"/api/checkpoints/{cand_id}/promote"
    if not gate["passed"]:  # the computed verdict decides which path this run checks
        refused = call(server, admin, "POST", promote, {})
        assert refused.status_code == 409 and "failed the validation gate" in refused.text
        promoted = call(server, admin, "POST", promote, {"reason": "checked by hand"})
    else:
        promoted = call(server, admin, "POST", promote, {})
    assert promoted.status_code == 200 and promoted.json()["status"] == "active", promoted.text
    wait_delivered(server, cand_id)
    ws.send(type="decide", t=0, action=None)
    notice = ws.next("checkpoint")  # the overseer page's notice, sent as the swap happens
    assert notice["checkpoint_id"] == cand_id and notice["t"] == 1
    assert ws.next("proposal", where=lambda m: m["t"] == 1)["checkpoint_id"] == cand_id

    back = call(server, admin, "POST", "/api/checkpoints/rollback", {})
    assert back.status_code == 200 and back.json()["id"] == active_id
    wait_delivered(server, active_id)
    ws.send(type="decide", t=1, action=None)
    assert ws.next("proposal", where=lambda m: m["t"] == 2)["checkpoint_id"] == active_id
    again = call(server, admin, "POST", "/api/checkpoints/rollback", {"to": active_id})
    assert again.status_code == 409 and "already active" in again.text
    call(server, admin, "POST", f"/api/sorties/{live['id']}/stop")
    with server.client(admin) as c:
        steps = c.get(f"/api/sorties/{live['id']}/steps").json()["items"]
    assert [s["checkpoint_id"] for s in steps[:2]] == [active_id, cand_id]


def test_a_retrain_on_too_few_interventions_fails_with_the_reason_over_rest(server, tokens):
    admin = tokens.admin
    sid = fly_auto(server, admin, steps=3)
    with server.client(admin) as c:
        interventions = c.get(f"/api/sorties/{sid}").json()["interventions"]
    r = call(server, admin, "POST", "/api/jobs", {"sortie_ids": [sid]})
    assert r.status_code == 201, r.text
    store = server.state.store
    worker = Worker(store.engine, store.data_dir, WorkerSettings(name="w-few", gate=SMALL_GATE))
    assert worker.run(exit_when_idle=True) == 1
    job = call(server, admin, "GET", f"/api/jobs/{r.json()['id']}").json()
    assert job["status"] == "failed" and job["result_checkpoint_id"] is None, job
    assert job["error"].startswith(f"too few interventions to retrain: {interventions} in")
    assert "the minimum is 10; no candidate was produced" in job["error"]


def test_online_mode_is_switched_per_live_sortie(server, tokens):
    with server.client(tokens.overseer) as c:
        sid = c.post(
            "/api/sorties", json={"preset": "easy", "river_seed": 3, "ic_seed": 1, "mode": "gate"}
        ).json()["id"]
        c.post(f"/api/sorties/{sid}/start")
        before = c.get(f"/api/sorties/{sid}/online").json()
        assert before == {"sortie_id": sid, "enabled": False, "every": None, "jobs": []}
        on = c.post(f"/api/sorties/{sid}/online", json={"enabled": True, "every": 5})
        assert on.status_code == 200 and on.json() == {
            "sortie_id": sid,
            "enabled": True,
            "every": 5,
            "jobs": [],
        }
        run = server.state.manager.get(sid)
        retrainer = server.state.online_retrainers[sid]
        assert retrainer in run.loop.observers and retrainer.every == 5
        assert c.get(f"/api/sorties/{sid}/online").json() == on.json()
        bad = c.post(f"/api/sorties/{sid}/online", json={"enabled": True, "every": 0})
        assert bad.status_code == 422
        off = c.post(f"/api/sorties/{sid}/online", json={"enabled": False})
        assert off.status_code == 200 and off.json()["enabled"] is False
        assert retrainer not in run.loop.observers
        c.post(f"/api/sorties/{sid}/stop")
        ended = c.post(f"/api/sorties/{sid}/online", json={"enabled": True})
        assert ended.status_code == 404 and "not flying" in ended.json()["detail"]
        gone = c.get(f"/api/sorties/{sid}/online")
        assert gone.status_code == 404 and "not flying" in gone.json()["detail"]
