"""The evaluations: every controller flies every spec, reproducibly, through the loop."""

from __future__ import annotations

import pytest

from core.learn.rollout import (
    EvalResult,
    RolloutError,
    evaluate_overseer_alone,
    evaluate_policy,
    evaluate_random,
    make_env_factory,
)
from core.learn.seeds import EpisodeSpec
from tests.core.runner.policies import forward_net


def test_evaluations_and_baselines() -> None:
    factory = make_env_factory("medium", max_steps=80)
    specs = [EpisodeSpec(0, 0), EpisodeSpec(1, 1)]
    rand = evaluate_random(factory, specs, seed=0)
    alone = evaluate_overseer_alone(factory, specs)
    net = forward_net()
    pol = evaluate_policy(factory, net, specs, greedy=True, name="forward")
    for r in (rand, alone, pol):
        assert isinstance(r, EvalResult) and len(r.episodes) == 2
        d = r.to_dict()
        assert d["n_episodes"] == 2 and sum(d["end_reasons"].values()) == 2
        # Evaluations keep the totals, not the record.
        assert all(e.history == () and e.final_obs is None for e in r.episodes)
    assert [e.river_seed for e in alone.episodes] == [0, 1]
    # The overseer flies the full 80 steps and covers far more than random proposals.
    assert all(e.steps == 80 for e in alone.episodes)
    assert alone.mean_coverage > rand.mean_coverage + 0.05
    # Controllers flying alone report no intervention.
    assert rand.intervention_rate == alone.intervention_rate == pol.intervention_rate == 0.0
    assert evaluate_random(factory, specs, seed=0).to_dict() == rand.to_dict()
    with pytest.raises(RolloutError):
        evaluate_random(factory, [], seed=0)
