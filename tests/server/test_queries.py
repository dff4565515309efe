"""Queries in the live console: settings on create and the admin's defaults, the query
message without its proposal, answers and skips over the WebSocket and REST, refusals,
what the store then holds, and labels per sortie."""

from __future__ import annotations

import pytest

from tests.server.conftest import SortieSocket

pytestmark = pytest.mark.timeout(120)

UP = [0, 1, 1, 1]
ASKING = {"rule": "Q1", "label_budget": 3, "min_gap": 1}  # one ask in every 2 steps


@pytest.mark.parametrize(
    "queries, reason",
    [
        ({"rule": "Q9"}, "unknown query rule"),
        ({"rule": "Q1", "label_budget": -1}, "label_budget"),
        ({"rule": "Q1", "min_gap": 0}, "min_gap"),
        ({"rule": "Q1", "label_budget": "5"}, "integer"),
        ({"rule": "Q1", "budget": 5}, "extra"),
    ],
)
def test_bad_query_settings_are_refused_with_a_reason(server, tokens, queries, reason):
    with server.client(tokens.overseer) as c:
        before = c.get("/api/sorties").json()["total"]
        r = c.post("/api/sorties", json={"preset": "easy", "queries": queries})
        assert r.status_code == 422 and reason in r.text.lower(), r.text
        assert c.get("/api/sorties").json()["total"] == before  # nothing was stored


def test_the_admin_sets_the_default_and_a_sortie_without_its_own_takes_it(server, tokens):
    with server.client(tokens.overseer) as c:
        assert c.get("/api/queries/defaults").json()["rule"] == "off"
        assert c.put("/api/queries/defaults", json={"rule": "Q1"}).status_code == 403
    with server.client(tokens.admin) as admin:
        r = admin.put("/api/queries/defaults", json={"rule": "Q2", "label_budget": 7})
        assert r.status_code == 200 and r.json()["source"] == "admin", r.text
        bad = admin.put("/api/queries/defaults", json={"rule": "nope"})
        assert bad.status_code == 422 and "unknown query rule" in bad.text
        assert admin.put("/api/queries/defaults", json={}).status_code == 422
        assert admin.get("/api/queries/defaults").json()["label_budget"] == 7  # unchanged
    try:
        with server.client(tokens.overseer) as c:
            made = c.post("/api/sorties", json={"preset": "easy"}).json()
            assert made["queries"] == {"rule": "Q2", "label_budget": 7, "min_gap": 5}
            assert made["labels"]["label_budget"] == 7 and made["labels"]["labels_used"] == 0
            own = c.post("/api/sorties", json={"preset": "easy", "queries": {"min_gap": 9}})
            assert own.json()["queries"] == {"rule": "Q2", "label_budget": 7, "min_gap": 9}
            for sid in (made["id"], own.json()["id"]):
                c.post(f"/api/sorties/{sid}/stop")
    finally:
        with server.client(tokens.admin) as admin:
            admin.put("/api/queries/defaults", json={"rule": "off", "label_budget": 150})


def test_a_query_hides_its_proposal_takes_an_answer_or_a_skip_and_is_stored(
    server, tokens, open_socket
):
    with server.client(tokens.overseer) as c:
        sid = c.post(
            "/api/sorties", json={"preset": "easy", "river_seed": 8, "queries": ASKING}
        ).json()["id"]
        ws: SortieSocket = open_socket(sid, tokens.overseer)
        c.post(f"/api/sorties/{sid}/start")
        answered = skipped = None
        for _ in range(12):  # decide plain steps, answer the first query, skip the second
            message = ws.next_any("proposal", "query")
            t = message["t"]
            if message["type"] == "proposal":
                ws.send(type="decide", t=t, action=None)
                ws.next("step", where=lambda m, t=t: m["t"] == t)
                continue
            assert {"action", "probs", "flies", "describe"}.isdisjoint(message)  # hidden
            assert message["kind"] == "demonstrate" and message["rule"] == "Q1"
            assert len(message["motions"]) == 8 and UP in [m["action"] for m in message["motions"]]
            if answered is None:
                ws.send(type="decide", t=t, action=None)  # approving unseen: refused
                assert "is a query" in ws.next("error")["detail"]
                ws.send(type="answer", t=t, motion=[2, 2, 1, 1])
                refused = ws.next("error")
                assert refused["code"] == 422 and "not a motion" in refused["detail"]
                ws.send(type="answer", t=t, motion=UP, skip=True)
                assert ws.next("error")["code"] == 422  # both a motion and a skip
                ws.send(type="answer", t=t, motion=UP)
                reply = ws.next("answered")
                assert reply["answer"] == "demonstrated" and reply["proposed"]
                step = ws.next("step", where=lambda m, t=t: m["t"] == t)
                assert step["executed"] == UP and step["demonstrated"] and not step["intervened"]
                assert step["labels"]["labels_used"] == 1 and step["labels"]["label_budget"] == 3
                stale = c.post(f"/api/sorties/{sid}/answers", json={"t": t, "motion": UP})
                assert stale.status_code == 409 and "already answered" in stale.text
                answered = t
            else:
                r = c.post(f"/api/sorties/{sid}/answers", json={"t": t, "skip": True})
                assert r.status_code == 200 and r.json()["answer"] == "skipped", r.text
                shown = ws.next("proposal", where=lambda m, t=t: m["t"] == t)  # now shown
                ws.send(type="decide", t=t, action=None)
                ws.next("step", where=lambda m, t=t: m["t"] == t)
                skipped = t
                break
        assert answered is not None and skipped is not None and shown["action"]
        r = c.post(f"/api/sorties/{sid}/answers", json={"t": skipped + 1, "motion": UP})
        assert r.status_code in (409, 422)  # not the open query (or none open yet)
        c.post(f"/api/sorties/{sid}/stop")
        asked = c.get(f"/api/sorties/{sid}/steps", params={"query": "asked"}).json()["items"]
        assert [s["t"] for s in asked] == [answered, skipped]
        q = asked[0]["query"]
        assert q["rule"] == "Q1" and q["answer"] == "demonstrated"
        assert q["probability"] == pytest.approx(0.5) and q["score"] is not None
        assert asked[0]["decided_by"] == "olga" and asked[0]["executed_action"] == UP
        assert asked[1]["query"]["answer"] == "skipped" and not asked[1]["intervened"]
        bad = c.get(f"/api/sorties/{sid}/steps", params={"query": "maybe"})
        assert bad.status_code == 422
    with server.client(tokens.annotator) as a:  # relabelled like any decision
        yaw = [1, 0, 1, 1]
        body = {"intervened": False, "human_action": yaw, "reason": "I meant yaw"}
        r = a.post(f"/api/steps/{asked[0]['id']}/relabels", json=body)
        assert r.status_code == 201, r.text
        again = a.get(f"/api/sorties/{sid}/steps/{answered}").json()
        assert again["effective"]["human_action"] == yaw and not again["effective"]["intervened"]
        assert again["query"]["answer"] == "demonstrated" and again["executed_action"] == UP
        plain = next(
            s for s in a.get(f"/api/sorties/{sid}/steps").json()["items"] if not s["query"]
        )
        r = a.post(f"/api/steps/{plain['id']}/relabels", json={**body, "reason": "approval"})
        assert r.status_code == 201 and r.json()["human_action"] is None  # no motion off a query
    with server.client(tokens.admin) as admin:
        rows = admin.get("/api/stats/labels").json()["sorties"]
        (row,) = [r for r in rows if r["sortie_id"] == sid]
        assert (row["queries_answered"], row["queries_skipped"], row["queries_asked"]) == (1, 1, 2)
        assert row["labels"] == row["interventions"] + 1 and row["query_rule"] == "Q1"
        assert row["approvals"] == row["reviewed_steps"] - row["interventions"] - 1
