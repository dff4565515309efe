"""Concurrent writers lose nothing and duplicate nothing (each thread has its own engine)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from sqlalchemy import func, select

from storage.db import make_engine, make_sessionmaker
from storage.jobs import claim_next_job, enqueue_retrain
from storage.models import Step
from storage.recorder import SortieRecorder, StepRecord

N_WRITERS = 4
STEPS_EACH = 60


def _write_sortie(db_url: str, vehicle_id: int, seed: int) -> int:
    engine = make_engine(db_url)
    try:
        recorder = SortieRecorder(engine)
        sortie = recorder.start_sortie(vehicle_id=vehicle_id, ic_seed=seed)
        rng = np.random.default_rng(seed)
        for t in range(STEPS_EACH):
            action = tuple(int(v) for v in rng.integers(0, 3, 4))
            recorder.record_step(
                sortie,
                StepRecord(
                    t=t,
                    obs=rng.integers(0, 2, 256),
                    agent_action=action,
                    executed_action=action,
                    intervened=False,
                ),
            )
        return sortie
    finally:
        engine.dispose()


@pytest.mark.timeout(120)
def test_concurrent_step_writers_lose_nothing(db_url, session, world):
    with ThreadPoolExecutor(N_WRITERS) as pool:
        sorties = list(
            pool.map(lambda s: _write_sortie(db_url, world.vehicle_id, s), range(N_WRITERS))
        )
    assert len(set(sorties)) == N_WRITERS
    rows = session.execute(
        select(Step.sortie_id, func.count(), func.count(func.distinct(Step.t))).group_by(
            Step.sortie_id
        )
    ).all()
    assert sorted(rows) == sorted((s, STEPS_EACH, STEPS_EACH) for s in sorties)


@pytest.mark.timeout(120)
def test_concurrent_workers_claim_each_job_exactly_once(db_url, engine, session, world):
    sortie = SortieRecorder(engine).start_sortie(vehicle_id=world.vehicle_id)
    job_ids = {enqueue_retrain(session, method="spar-h", sortie_ids=[sortie]).id for _ in range(24)}

    def drain(worker: int) -> list[int]:
        eng = make_engine(db_url)
        try:
            with make_sessionmaker(eng)() as s:
                got = []
                while (job := claim_next_job(s, worker=f"w{worker}")) is not None:
                    got.append(job.id)
                return got
        finally:
            eng.dispose()

    with ThreadPoolExecutor(4) as pool:
        claimed = [j for got in pool.map(drain, range(4)) for j in got]
    assert sorted(claimed) == sorted(job_ids)  # every job once: none lost, none doubled
