"""GET /api/stats/interventions: the rates the admin page charts, from the stored steps."""

from __future__ import annotations

import numpy as np
import pytest

from storage.checkpoints import active_checkpoint
from storage.fleet import get_or_create_vehicle
from storage.models.sorties import DecisionSource
from storage.recorder import SortieRecorder, StepRecord

pytestmark = pytest.mark.timeout(60)


def _record(server, flags: list[bool], source: DecisionSource) -> tuple[int, int]:
    store = server.state.store
    with store.sessions() as s:
        vehicle_id = get_or_create_vehicle(s, name="stats-sim", kind="sim").id
        active = active_checkpoint(s)
        assert active is not None
        active_id = active.id
    recorder = SortieRecorder(store.engine)
    sid = recorder.start_sortie(vehicle_id=vehicle_id, start_checkpoint_id=active_id)
    steps = [
        StepRecord(
            t=t,
            obs=np.zeros(256, dtype=np.uint8),
            agent_action=(1, 1, 0, 1),
            human_action=(1, 2, 1, 1) if flag else None,
            executed_action=(1, 2, 1, 1) if flag else (1, 1, 0, 1),
            intervened=flag,
            checkpoint_id=active_id,
            decision_source=source,
        )
        for t, flag in enumerate(flags)
    ]
    recorder.record_steps(sid, steps)
    recorder.end_sortie(sid, end_reason=None)
    return sid, active_id


def test_rates_per_sortie_and_checkpoint_over_http(server, tokens):
    reviewed, ckpt = _record(server, [True, False, False, True, False], DecisionSource.HUMAN)
    unreviewed, _ = _record(server, [False, False], DecisionSource.AUTO)
    with server.client(tokens.admin) as c:
        r = c.get("/api/stats/interventions", params={"sorties": 500})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["reviewed_sources"] == ["human", "scripted"]
        by_id = {s["sortie_id"]: s for s in body["sorties"]}
        assert [s["sortie_id"] for s in body["sorties"]] == sorted(by_id)  # oldest first
        mine = by_id[reviewed]
        assert (mine["steps"], mine["reviewed_steps"], mine["interventions"]) == (5, 5, 2)
        assert mine["rate"] == pytest.approx(0.4) and mine["ended"] is True
        expected = {"steps": 5, "reviewed_steps": 5, "interventions": 2, "rate": 0.4}
        assert mine["by_checkpoint"] == [{"checkpoint_id": ckpt, **expected}]
        assert by_id[unreviewed]["rate"] is None and by_id[unreviewed]["reviewed_steps"] == 0
        per_ckpt = {x["checkpoint_id"]: x for x in body["checkpoints"]}
        assert per_ckpt[ckpt]["interventions"] >= 2 and per_ckpt[ckpt]["method"]

        latest = c.get("/api/stats/interventions", params={"sorties": 1}).json()
        assert [s["sortie_id"] for s in latest["sorties"]] == [unreviewed]
        for bad in ("0", "501", "many"):
            refused = c.get("/api/stats/interventions", params={"sorties": bad})
            assert refused.status_code == 422 and "sorties" in refused.text, bad
