from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from core.buffer import HitlBuffer
from storage.dataset import (
    build_buffer,
    build_preferences,
    build_shadow_episodes,
    recent_sorties,
    sortie_river_seeds,
)
from storage.errors import DatasetError, UnknownSortieError
from storage.fleet import get_or_create_sim_scenario
from storage.models import DecisionSource, Step
from storage.recorder import SortieRecorder, StepRecord
from storage.relabels import relabel_step
from tests.exact import raises_exactly
from tests.storage.rollouts import record_rollout, synthetic_rollout


def assert_same_buffer(got: HitlBuffer, want: HitlBuffer) -> None:
    """Step by step: grid bits, actions, flags, labels, log-probs, rewards, endings."""
    assert [len(e) for e in got.episodes] == [len(e) for e in want.episodes]
    for g, w in zip(got.steps(), want.steps(), strict=True):
        np.testing.assert_array_equal(g.obs, w.obs)
        assert g.obs.dtype == np.uint8
        assert (g.agent_action, g.human_action, g.executed_action) == (
            w.agent_action,
            w.human_action,
            w.executed_action,
        )
        assert (g.intervened, g.excluded, g.done, g.end_reason) == (
            w.intervened,
            w.excluded,
            w.done,
            w.end_reason,
        )
        assert g.label == pytest.approx(w.label)
        assert g.agent_logp == pytest.approx(w.agent_logp, abs=1e-12)
        assert g.true_reward == pytest.approx(w.true_reward)
        assert g.relabelled == w.relabelled


def test_stored_sorties_give_the_in_memory_buffer(engine, session, world):
    recorder = SortieRecorder(engine)
    rollouts = [synthetic_rollout(seed=s, n_steps=12 + s) for s in range(3)]
    ids = [record_rollout(recorder, r, vehicle_id=world.vehicle_id) for r in rollouts]
    want = HitlBuffer()
    for r in rollouts:
        want.append_episode(r.steps)
    got = build_buffer(session, ids)
    assert_same_buffer(got, want)
    assert got.n_interventions == want.n_interventions > 0
    # episodes come in the order asked for
    assert_same_buffer(build_buffer(session, ids[::-1]), HitlBuffer(want.episodes[::-1]))


def test_preferences_are_the_intervened_steps_where_the_human_disagreed(engine, session, world):
    rollout = synthetic_rollout(seed=4, n_steps=30)
    sortie = record_rollout(SortieRecorder(engine), rollout, vehicle_id=world.vehicle_id)
    pairs = build_preferences(build_buffer(session, [sortie]))
    want = [
        (t, s.human_action, s.agent_action)
        for t, s in enumerate(rollout.steps)
        if s.intervened and s.human_action != s.agent_action
    ]
    assert [(p.t, p.preferred, p.rejected) for p in pairs] == want
    # the overseer also "intervened" with the agent's own action: not a preference
    assert sum(s.intervened for s in rollout.steps) > len(want) > 0


def test_unknown_or_repeated_sorties_and_gaps_are_refused(engine, session, world):
    recorder = SortieRecorder(engine)
    rollout = synthetic_rollout(seed=5, n_steps=5)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    for rec in rollout.records[:2] + rollout.records[3:]:
        recorder.record_step(sortie, rec)
    with pytest.raises(DatasetError, match="no step t=2"):
        build_buffer(session, [sortie])
    with pytest.raises(UnknownSortieError, match=r"\[77\]"):
        build_buffer(session, [sortie, 77])
    with pytest.raises(DatasetError, match="repeat"):
        build_buffer(session, [sortie, sortie])
    empty = recorder.start_sortie(vehicle_id=world.vehicle_id)
    with pytest.raises(DatasetError, match="no recorded steps"):
        build_buffer(session, [empty])


def test_dataset_refusals_say_exactly_why(engine, session, world):
    recorder = SortieRecorder(engine)
    rollout = synthetic_rollout(seed=5, n_steps=5)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    for rec in rollout.records[:2] + rollout.records[3:]:
        recorder.record_step(sortie, rec)
    with raises_exactly(DatasetError, f"sortie {sortie} has no step t=2 (gap in record)"):
        build_buffer(session, [sortie])
    with raises_exactly(UnknownSortieError, "sorties [77, 78] do not exist"):
        build_buffer(session, [77, sortie, 78])
    with raises_exactly(DatasetError, f"sortie ids must not repeat: [{sortie}, {sortie}]"):
        build_buffer(session, [sortie, sortie])
    empty = recorder.start_sortie(vehicle_id=world.vehicle_id)
    with raises_exactly(DatasetError, f"sortie {empty} has no recorded steps"):
        build_buffer(session, [empty])


def test_only_each_steps_latest_revision_applies_and_only_to_its_own_sortie(engine, session, world):
    recorder = SortieRecorder(engine)
    rollouts = [synthetic_rollout(seed=s, n_steps=6) for s in (21, 22)]
    ids = [record_rollout(recorder, r, vehicle_id=world.vehicle_id) for r in rollouts]
    steps = session.scalars(select(Step).where(Step.sortie_id == ids[1]).order_by(Step.t)).all()
    target = steps[2]
    for label, excluded in ((0.5, False), (-1.0, True)):
        relabel_step(
            session,
            step_id=target.id,
            author_id=world.annotator.id,
            reason="x",
            label=label,
            excluded=excluded,
        )
    buffer = build_buffer(session, ids)
    untouched = HitlBuffer()
    untouched.append_episode(rollouts[0].steps)
    assert_same_buffer(HitlBuffer([buffer.episodes[0]]), untouched)  # sortie 1 unaffected
    got = buffer.episodes[1][2]
    assert (got.label, got.excluded, got.relabelled) == (-1.0, True, True)
    assert [s.relabelled for s in buffer.episodes[1]] == [t == 2 for t in range(6)]
    single = build_buffer(session, [ids[1]])
    assert single.episodes[0][2].excluded and len(single.episodes) == 1


def test_preference_pairs_name_their_episode_step_and_observation(engine, session, world):
    recorder = SortieRecorder(engine)
    rollouts = [synthetic_rollout(seed=s, n_steps=20) for s in (4, 6)]
    ids = [record_rollout(recorder, r, vehicle_id=world.vehicle_id) for r in rollouts]
    pairs = build_preferences(build_buffer(session, ids))
    want = [
        (e, t, s.human_action, s.agent_action)
        for e, r in enumerate(rollouts)
        for t, s in enumerate(r.steps)
        if s.intervened and s.human_action != s.agent_action
    ]
    assert [(p.episode, p.t, p.preferred, p.rejected) for p in pairs] == want
    assert {p.episode for p in pairs} == {0, 1}
    for p in pairs:
        np.testing.assert_array_equal(p.obs, rollouts[p.episode].steps[p.t].obs)


def test_river_seeds_of_the_sorties_asked_for_and_only_simulated_ones(engine, session, world):
    recorder = SortieRecorder(engine)
    other_river = get_or_create_sim_scenario(session, preset="hard", river_seed=7)
    on_0 = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
    on_7 = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=other_river.id)
    nowhere = recorder.start_sortie(vehicle_id=world.vehicle_id)
    assert sortie_river_seeds(session, [on_0, on_7, nowhere]) == {0, 7}
    assert sortie_river_seeds(session, [on_7]) == {7}
    assert sortie_river_seeds(session, [nowhere]) == set()


def test_recent_sorties_are_the_latest_ended_ones_with_steps(engine, session, world):
    recorder = SortieRecorder(engine)
    flown = [
        record_rollout(recorder, synthetic_rollout(seed=s, n_steps=2), vehicle_id=world.vehicle_id)
        for s in range(4)
    ]
    recorder.start_sortie(vehicle_id=world.vehicle_id)  # newest, but no step recorded
    # Open, with steps: still being recorded, so never a shadow sortie (two reads of it
    # would not agree on its length).
    flying = recorder.start_sortie(vehicle_id=world.vehicle_id)
    for rec in synthetic_rollout(seed=9, n_steps=2).records:
        recorder.record_step(flying, rec)
    assert recent_sorties(session, limit=2) == [flown[3], flown[2]]
    assert recent_sorties(session, exclude=[flown[3], flown[1]], limit=2) == [flown[2], flown[0]]
    assert recent_sorties(session) == flown[::-1]  # default limit 5, only 4 have steps
    assert recent_sorties(session, limit=0) == [] and recent_sorties(session, limit=-1) == []


def test_shadow_episodes_say_which_steps_someone_decided(engine, session, world):
    recorder = SortieRecorder(engine)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    sources = [
        DecisionSource.HUMAN,
        DecisionSource.AUTO,
        DecisionSource.TIMEOUT,
        DecisionSource.SCRIPTED,
        None,
        DecisionSource.AUTO,
    ]
    ids = [
        recorder.record_step(
            sortie,
            StepRecord(
                t=t,
                obs=np.zeros(256, dtype=np.uint8),
                agent_action=(1, 1, 0, 1),
                executed_action=(1, 1, 0, 1),
                intervened=False,
                decision_source=source,
            ),
        )
        for t, source in enumerate(sources)
    ]
    relabel_step(session, step_id=ids[5], author_id=world.annotator.id, reason="seen later")
    other = record_rollout(
        recorder, synthetic_rollout(seed=8, n_steps=3), vehicle_id=world.vehicle_id
    )
    shadow = build_shadow_episodes(session, [other, sortie])
    assert shadow.sortie_ids == (other, sortie)
    assert shadow.reviewed[1] == (True, False, False, True, True, True)
    assert shadow.reviewed[0] == (True, True, True)  # no decision source recorded
    assert_same_buffer(shadow.buffer, build_buffer(session, [other, sortie]))


def test_steps_recorded_out_of_order_come_back_in_time_order(engine, session, world):
    recorder = SortieRecorder(engine)
    rollout = synthetic_rollout(seed=12, n_steps=4)
    sortie = recorder.start_sortie(vehicle_id=world.vehicle_id)
    recorder.record_steps(sortie, rollout.records[::-1])  # t = 3, 2, 1, 0
    want = HitlBuffer()
    want.append_episode(rollout.steps)
    assert_same_buffer(build_buffer(session, [sortie]), want)
