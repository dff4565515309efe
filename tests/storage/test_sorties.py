"""Reading sorties and their steps: existence, the open ones, a page of steps, one step."""

from __future__ import annotations

from storage.recorder import SortieRecorder
from storage.sorties import open_sortie_ids, sortie_exists, step_at, step_page
from tests.storage.conftest import World
from tests.storage.rollouts import record_rollout, synthetic_rollout


def _recorded(recorder: SortieRecorder, world: World, *, seed: int, n_steps: int) -> int:
    """A finished sortie of ``n_steps`` synthetic steps; its id."""
    return record_rollout(
        recorder, synthetic_rollout(seed=seed, n_steps=n_steps), vehicle_id=world.vehicle_id
    )


def test_a_sortie_exists_once_recorded_and_is_open_until_it_ends(engine, session, world):
    recorder = SortieRecorder(engine)
    ended = _recorded(recorder, world, seed=1, n_steps=3)
    flying = recorder.start_sortie(vehicle_id=world.vehicle_id)
    also_flying = recorder.start_sortie(vehicle_id=world.vehicle_id)
    assert sortie_exists(session, ended) and sortie_exists(session, flying)
    assert not sortie_exists(session, also_flying + 1)
    assert sorted(open_sortie_ids(session)) == [flying, also_flying]
    recorder.end_sortie(flying, end_reason=None)
    assert open_sortie_ids(session) == [also_flying]


def test_a_page_of_steps_is_in_time_order_with_the_count_of_all_that_match(engine, session, world):
    recorder = SortieRecorder(engine)
    rollout = synthetic_rollout(seed=5, n_steps=12)
    sortie = record_rollout(recorder, rollout, vehicle_id=world.vehicle_id)
    other = _recorded(recorder, world, seed=6, n_steps=4)

    steps, total = step_page(session, sortie, offset=3, limit=4)
    assert [s.t for s in steps] == [3, 4, 5, 6] and total == 12
    assert {s.sortie_id for s in steps} == {sortie}

    overridden = [r.t for r in rollout.records if r.intervened]
    others = [r.t for r in rollout.records if not r.intervened]
    assert 0 < len(overridden) < 12  # the rollout has both kinds of step
    steps, total = step_page(session, sortie, offset=0, limit=100, intervened=True)
    assert [s.t for s in steps] == overridden and total == len(overridden)
    steps, total = step_page(session, sortie, offset=1, limit=2, intervened=False)
    assert [s.t for s in steps] == others[1:3] and total == len(others)

    assert step_page(session, sortie, offset=12, limit=5) == ([], 12)
    assert step_page(session, other + 1, offset=0, limit=5) == ([], 0)


def test_one_step_is_found_by_its_sortie_and_index(engine, session, world):
    recorder = SortieRecorder(engine)
    first = _recorded(recorder, world, seed=7, n_steps=5)
    second = _recorded(recorder, world, seed=8, n_steps=2)
    step = step_at(session, first, 4)
    assert step is not None and (step.sortie_id, step.t) == (first, 4)
    assert step_at(session, second, 4) is None  # the other sortie has no step 4
    found = step_at(session, second, 1)
    assert found is not None and found.sortie_id == second
