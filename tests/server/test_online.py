"""Online mode: every N steps with new interventions, a retrain through the worker and the
fast gate, promoted automatically, proposing in the same sortie a few steps later."""

from __future__ import annotations

import threading
import time
from dataclasses import replace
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
from tests.server.worker import conftest as worker_fixtures
from tests.server.worker.conftest import SMALL_GATE, Store

pg_cluster = worker_fixtures.pg_cluster
pg_template = worker_fixtures.pg_template
sqlite_template = worker_fixtures.sqlite_template
backend = worker_fixtures.backend
db_url = worker_fixtures.db_url
engine = worker_fixtures.engine
session = worker_fixtures.session
world = worker_fixtures.world
store = worker_fixtures.store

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
        # Margin 1: the simulated check cannot fail, so the verdict is the structural checks'.
        fast = replace(SMALL_GATE, margin=1.0, n_rivers=1, ics_per_river=1)
        worker = Worker(
            store.engine,
            store.data_dir,
            WorkerSettings(name="w-online", poll_s=0.02, gate=SMALL_GATE, fast_gate=fast),
        )
        worker_thread = threading.Thread(target=worker.run)
        online = OnlineRetrainer(store.sessions, sortie_id, every=5)
        decider = Paced(ScriptedDecider(ScriptedOverseer(seed=0), flight.env), 0.05)
        loop = flight.loop(decider, [online])
        watcher.start()
        worker_thread.start()
        assert worker.ready.wait(60)
        try:
            loop.start(flight.frame)
            loop.run(max_steps=150)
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
        assert first.config["gate"] == "fast" and first.config["auto_promote"] is True
        assert first.method == "SPAR-HA" and first.priority > 0
        assert sortie_id in first.sortie_ids
        candidate = get_checkpoint(s, first.result_checkpoint_id)
        report = candidate.gate_report
        assert report is not None and report["passed"], report
        assert report["settings"]["n_rivers"] == 1  # the fast path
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
