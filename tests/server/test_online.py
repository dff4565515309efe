"""Online mode: every N steps with new interventions, a retrain through the worker and the
gate, promoted automatically, proposing in the same sortie a few steps later; the floor
and the promotion cooldown decided when the job is queued."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from core.overseer.scripted import ScriptedOverseer
from core.runner import ScriptedDecider
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision
from server.online import OnlineRetrainer
from server.swap import ActiveCheckpointWatcher, CheckpointSwapper
from server.worker import Worker, WorkerSettings
from storage.checkpoints import active_checkpoint, get_checkpoint, trained_on
from storage.jobs import get_job
from storage.models import JobStatus
from tests.server.sim_sortie import sim_sortie
from tests.server.worker.conftest import PASSING_GATE, Store

# The store fixtures (the worker tests', novice active) come from tests/server/conftest.py.
pytestmark = [
    pytest.mark.parametrize("backend", ["sqlite"], indirect=True),
    pytest.mark.timeout(120),
]


class Paced:
    """The scripted overseer at a pace a person could keep (so a retrain can land)."""

    def __init__(self, inner: ScriptedDecider, period_s: float) -> None:
        self.inner, self.period_s = inner, period_s

    def decide(self, request: DecisionRequest) -> Decision:
        time.sleep(self.period_s)
        return self.inner.decide(request)


def test_online_mode_retrains_promotes_and_the_same_sortie_flies_the_new_weights(
    store: Store, tmp_path: Path
):
    with sim_sortie(store, tmp_path, "sim-online") as flight:
        sortie_id = flight.sortie_id
        watcher = ActiveCheckpointWatcher(
            store.sessions, CheckpointSwapper(lambda: [flight.slot]), interval_s=0.02
        )
        # The simulated checks cannot fail: the verdict is the structural checks' (the
        # product's gate is judged in tests/core/learn/test_validation_gate.py).
        worker = Worker(
            store.engine,
            store.data_dir,
            WorkerSettings(name="w-online", poll_s=0.02, gate=PASSING_GATE, min_interventions=1),
        )
        worker_thread = threading.Thread(target=worker.run)
        # A floor of one intervention: this test is about the loop, not the floor.
        online = OnlineRetrainer(store.sessions, sortie_id, every=5, min_interventions=1)
        decider = Paced(ScriptedDecider(ScriptedOverseer(seed=0), flight.env), 0.05)
        watcher.start()
        worker_thread.start()
        assert worker.ready.wait(60)
        try:
            flight.fly(decider, [online], max_steps=150)
        finally:
            online.close()
            worker.stop()
            worker_thread.join(timeout=60)
            watcher.stop()
    assert online.jobs, "no online retrain was queued (no intervention in the sortie?)"
    with store.sessions() as s:
        first = get_job(s, online.jobs[0])
        assert first.status is JobStatus.SUCCEEDED, first.error
        assert first.result_checkpoint_id is not None
        assert first.config["gate"] == "full" and first.config["auto_promote"] is True
        assert first.config["promote_only_if_decisive"] is False  # nothing promoted before it
        assert first.method == "SPAR-Q" and first.priority > 0
        assert sortie_id in first.sortie_ids
        candidate = get_checkpoint(s, first.result_checkpoint_id)
        report = candidate.gate_report
        assert report is not None and report["passed"], report
        assert report["settings"]["n_rivers"] == PASSING_GATE.n_rivers
        assert sortie_id in trained_on(s, candidate.id)
        active = active_checkpoint(s)
        assert active is not None and active.id != store.novice_id  # promoted (maybe later ones)
        proposed = [
            c
            for (c,) in s.execute(
                __import__("sqlalchemy").text(
                    "SELECT checkpoint_id FROM steps WHERE sortie_id = :s ORDER BY t"
                ),
                {"s": sortie_id},
            )
        ]
    assert proposed[0] == store.novice_id
    assert candidate.id in proposed  # the same sortie flew the retrained weights
    switch = proposed.index(candidate.id)
    assert switch >= 5 and all(c != store.novice_id for c in proposed[switch:])


def _finish(store: Store, job_id: int, *, promoted: bool) -> None:
    """What a worker leaves in an online job's row: succeeded, promoted or not."""
    from storage.checkpoints import register_candidate
    from storage.jobs import claim_next_job, report_progress, succeed_job

    with store.sessions() as s:
        assert claim_next_job(s, worker="w") is not None
        report_progress(s, job_id, 0.99, detail={"stage": "gated", "promoted": promoted})
        row = register_candidate(
            s, method="SPAR-HA", config={"job_id": job_id}, sha256=f"{job_id:064x}", path="x.pt"
        )
        succeed_job(s, job_id, result_checkpoint_id=row.id, worker="w")


def test_the_floor_and_the_cooldown_are_decided_when_a_job_is_queued(store: Store):
    """No job while the cumulative buffer holds fewer interventions than the floor; after a
    promotion, jobs triggered within ``promote_every`` steps of it ask for decisive evidence."""
    from storage.jobs import recorded_interventions

    sortie = store.others[0]
    with store.sessions() as s:
        have = recorded_interventions(s, [sortie])
    assert have > 0
    starved = OnlineRetrainer(store.sessions, sortie, min_interventions=have + 1)
    assert starved.submit_now(9).result() is None and starved.jobs == []
    online = OnlineRetrainer(store.sessions, sortie, min_interventions=have, promote_every=50)
    try:
        first = online.submit_now(9).result()
        assert first is not None
        _finish(store, first, promoted=True)
        soon = online.submit_now(19).result()  # 10 steps after the promoted job's trigger
        assert soon is not None and online.last_promoted_at == 9
        _finish(store, soon, promoted=False)
        later = online.submit_now(59).result()  # 50 steps after it
        assert later is not None
        with store.sessions() as s:
            flags = [get_job(s, j).config["promote_only_if_decisive"] for j in (first, soon, later)]
        assert flags == [False, True, False]
    finally:
        online.close()
        starved.close()
