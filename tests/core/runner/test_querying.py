"""The loop asking the scripted overseer to demonstrate, and what the buffer keeps."""

from __future__ import annotations

import pytest

from core.buffer import HitlBuffer
from core.overseer import OverseerConfig, ScriptedOverseer
from core.queries import QueryPlanner, QuerySettings
from core.runner import QueryingDecider, ScriptedDecider, Unreviewed, fly_episode, sim_rig
from core.runner.querying import with_queries
from core.sim import RiverConfig, RiverEnv
from tests.core.runner.policies import forward_net


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=80))


def test_queried_steps_fly_the_overseers_motion_and_are_labels_not_interventions(
    env: RiverEnv,
) -> None:
    planner = QueryPlanner(QuerySettings(rule="Q1", label_budget=1000, min_gap=4), seed=0)
    decider = QueryingDecider(
        ScriptedDecider(ScriptedOverseer(OverseerConfig(), seed=0), env), planner
    )
    rig = sim_rig(env, decider, ic_seed=0)
    episode = fly_episode(rig, forward_net(), seed=0)
    steps = list(episode.history)
    demos = [s for s in steps if s.demonstrated]
    assert len(demos) == planner.answered > 0
    assert abs(len(demos) - len(steps) / 8) <= 2  # one per stratum of 2g = 8 steps
    for s in demos:
        assert not s.intervened and s.executed_action == s.human_action
        assert s.query_probability == pytest.approx(1 / 8) and s.label_weight == pytest.approx(8)
    buffer = HitlBuffer([steps])
    assert buffer.n_labels == buffer.n_interventions + len(demos) == planner.labels_used
    assert episode.interventions == buffer.n_interventions  # a demonstration is no override


def test_an_off_planner_leaves_the_decider_alone_and_a_pilot_cannot_be_asked(env: RiverEnv) -> None:
    scripted = ScriptedDecider(ScriptedOverseer(OverseerConfig(), seed=0), env)
    assert with_queries(scripted, QueryPlanner(QuerySettings(), seed=0)) is scripted
    with pytest.raises(TypeError, match="cannot be asked"):
        with_queries(Unreviewed(), QueryPlanner(QuerySettings(rule="Q1"), seed=0))
