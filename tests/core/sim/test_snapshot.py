"""snapshot()/restore() continue an episode exactly as if it had never been interrupted."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim import EpisodeStateError, RiverEnv


def _actions(n: int, seed: int) -> list[tuple[int, ...]]:
    rng = np.random.default_rng(seed)
    return [
        (1, 1, 0, 1) if rng.random() < 0.5 else tuple(int(v) for v in rng.integers(0, 3, 4))
        for _ in range(n)
    ]


def _rollout(env: RiverEnv, actions) -> list:
    out = []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info, env.observed_mask()))
        if te or tr:
            break
    return out


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1, m1), (o2, r2, te2, tr2, i2, m2) in zip(a, b, strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(m1, m2)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        assert i1 == i2


@pytest.mark.parametrize("noise", [0.0, 0.8])
def test_restore_gives_an_identical_continuation(make_env, noise: float) -> None:
    env = make_env(perception_noise=noise, idle_limit=200)
    env.reset(seed=5)
    _rollout(env, [(1, 1, 0, 1)] * 8)
    snap = env.snapshot()
    before = env.current_info()
    actions = _actions(40, 2)
    first = _rollout(env, actions)
    if not (first[-1][2] or first[-1][3]):
        _rollout(env, [(1, 0, 1, 1)] * 3)  # wander off somewhere else, then come back
    env.restore(snap)
    assert env.current_info() == before
    _assert_same(first, _rollout(env, actions))


def test_snapshot_is_unaffected_by_later_steps(make_env) -> None:
    env = make_env()
    env.reset(seed=1)
    snap = env.snapshot()
    visited = snap.visited.copy()
    _rollout(env, [(1, 1, 0, 1)] * 15)
    np.testing.assert_array_equal(snap.visited, visited)
    env.restore(snap)
    assert env.current_info()["step"] == 0


def test_restore_reopens_an_ended_episode(make_env) -> None:
    env = make_env(max_steps=5)
    env.reset(seed=3)
    snap = env.snapshot()
    _rollout(env, [(1, 1, 1, 1)] * 5)
    env.restore(snap)
    _, _, _, _, info = env.step((1, 1, 0, 1))
    assert info["step"] == 1


def test_snapshot_of_another_river_is_refused(make_env) -> None:
    env = make_env()
    env.reset(seed=0)
    other = RiverEnv(preset="easy", river_seed=0)
    other.reset(seed=0)
    with pytest.raises(EpisodeStateError, match="cannot restore"):
        env.restore(other.snapshot())


@pytest.mark.parametrize("noise", [0.0, 0.8])
def test_advance_renders_on_demand_exactly_as_step_does(make_env, noise: float) -> None:
    # advance() leaves the camera for later; whatever reads it later (a mask, the
    # observation, a snapshot restored later) sees exactly what step() would have shown.
    stepped, advanced = make_env(perception_noise=noise), make_env(perception_noise=noise)
    stepped.reset(seed=4)
    advanced.reset(seed=4)
    for i, a in enumerate(_actions(30, 3)):
        obs, r, te, tr, info = stepped.step(a)
        r2, te2, tr2, info2 = advanced.advance(a)
        assert (r, te, tr) == (r2, te2, tr2) and info == info2
        if i % 3 == 0 and not (te or tr):  # the unrendered state, restored after a detour
            snap = advanced.snapshot()
            advanced.advance((1, 1, 0, 1))
            advanced.restore(snap)
        np.testing.assert_array_equal(advanced.observed_mask(), stepped.observed_mask())
        np.testing.assert_array_equal(advanced.current_observation(), obs)
        np.testing.assert_array_equal(advanced.deck_mask(), stepped.deck_mask())
        if te or tr:
            break
