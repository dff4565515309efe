"""SQLite group commit: overlapping step writes share a commit; a refused one fails alone."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from sqlalchemy import Connection, create_engine, func, select
from sqlalchemy.exc import OperationalError

from storage.errors import InvalidRecordError, SortieClosedError
from storage.group_commit import GroupCommit
from storage.models import Step
from storage.recorder import SortieRecorder, StepRecord
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(60)
# PostgreSQL commits each step alone: the SQLite store is the one under test.
sqlite_only = pytest.mark.parametrize("backend", ["sqlite"])


def _step(t: int) -> StepRecord:
    return StepRecord(
        t=t,
        obs=np.full(256, t % 2, dtype=np.uint8),
        agent_action=(1, 1, 0, 1),
        executed_action=(1, 1, 0, 1),
        intervened=False,
    )


def _queued(group: GroupCommit, n: int) -> None:
    wait_for(lambda: len(group._queue) >= n, 10, "the writers to queue", interval_s=0.001)


@sqlite_only
def test_steps_written_during_a_commit_share_the_next_one(engine, session, world):
    recorder = SortieRecorder(engine)
    group = recorder._group
    assert group is not None
    sorties = [recorder.start_sortie(vehicle_id=world.vehicle_id) for _ in range(6)]
    inside, release = threading.Event(), threading.Event()

    def slow(conn: Connection) -> int:  # holds the first commit open
        inside.set()
        release.wait(10)
        return 0

    with ThreadPoolExecutor(7) as pool:
        first = pool.submit(group.run, slow)
        assert inside.wait(10)
        writes = [pool.submit(recorder.record_step, s, _step(0)) for s in sorties[1:]]
        _queued(group, len(writes))
        assert not any(w.done() for w in writes)  # none is durable before its commit
        release.set()
        ids = [w.result() for w in writes]
        assert first.result() == 0
    assert group.commits == 2  # the five steps in one transaction, one commit
    assert len(set(ids)) == 5
    count = session.scalar(select(func.count()).select_from(Step))
    assert count == 5


@sqlite_only
def test_a_refused_step_fails_alone_in_a_shared_commit(engine, session, world):
    recorder = SortieRecorder(engine)
    group = recorder._group
    assert group is not None
    sortie, closed = (recorder.start_sortie(vehicle_id=world.vehicle_id) for _ in range(2))
    recorder.record_step(sortie, _step(0))
    recorder.end_sortie(closed, end_reason=None)
    inside, release = threading.Event(), threading.Event()

    def slow(conn: Connection) -> None:
        inside.set()
        release.wait(10)

    with ThreadPoolExecutor(4) as pool:
        pool.submit(group.run, slow)
        assert inside.wait(10)
        duplicate = pool.submit(recorder.record_step, sortie, _step(0))
        late = pool.submit(recorder.record_step, closed, _step(0))
        fine = pool.submit(recorder.record_step, sortie, _step(1))
        _queued(group, 3)
        release.set()
        with pytest.raises(InvalidRecordError, match="already recorded"):
            duplicate.result()
        with pytest.raises(SortieClosedError):
            late.result()
        assert fine.result() > 0
    rows = session.execute(select(Step.sortie_id, Step.t).order_by(Step.t)).all()
    assert rows == [(sortie, 0), (sortie, 1)]


def test_a_commit_that_fails_fails_its_writers_and_the_next_commit_still_runs(tmp_path):
    broken = create_engine(f"sqlite:///{tmp_path / 'missing' / 'spar.db'}")  # no such dir
    group = GroupCommit(broken)
    for _ in range(2):  # the failure does not leave the queue stuck "committing"
        with pytest.raises(OperationalError):
            group.run(lambda conn: 1)
    assert group.commits == 0
    broken.dispose()
