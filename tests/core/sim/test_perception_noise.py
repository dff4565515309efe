"""Perception noise: off by default, seeded and deterministic when on."""

from __future__ import annotations

import numpy as np
import pytest

from core.perception import patchify_mask
from core.sim.perception_noise import (
    add_bridge_shadow,
    add_glare,
    confuse_banks,
    corrupt_mask,
    flip_patches,
)

FORWARD = (1, 1, 0, 1)


def test_noise_is_off_by_default(make_env) -> None:
    env = make_env()
    assert env.config.perception_noise == 0.0
    obs, _ = env.reset(seed=2)
    for _ in range(20):
        np.testing.assert_array_equal(env.observed_mask(), env.render_mask())
        np.testing.assert_array_equal(obs, patchify_mask(env.render_mask()).reshape(-1))
        obs, _, te, tr, _ = env.step(FORWARD)
        if te or tr:
            break


def _observed_masks(env, seed: int, n: int) -> list[np.ndarray]:
    env.reset(seed=seed)
    masks = [env.observed_mask()]
    for _ in range(n):
        _, _, te, tr, _ = env.step(FORWARD)
        masks.append(env.observed_mask())
        if te or tr:
            break
    return masks


def test_noise_corrupts_deterministically(make_env) -> None:
    a = _observed_masks(make_env(perception_noise=1.0), seed=4, n=25)
    b = _observed_masks(make_env(perception_noise=1.0), seed=4, n=25)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    env = make_env(perception_noise=1.0)
    truth_differs = 0
    env.reset(seed=4)
    for _ in range(25):
        truth_differs += int(not np.array_equal(env.observed_mask(), env.render_mask()))
        _, _, te, tr, _ = env.step(FORWARD)
        if te or tr:
            break
    assert truth_differs >= 10
    c = _observed_masks(make_env(perception_noise=1.0), seed=5, n=25)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_noise_does_not_change_the_dynamics(make_env) -> None:
    clean, noisy = make_env(), make_env(perception_noise=0.7)
    clean.reset(seed=9)
    noisy.reset(seed=9)
    for _ in range(15):
        c, n = clean.step(FORWARD)[4], noisy.step(FORWARD)[4]
        assert c["pose"] == n["pose"] and c["segment"] == n["segment"]
        np.testing.assert_array_equal(clean.render_mask(), noisy.render_mask())


def _scene() -> tuple[np.ndarray, np.ndarray]:
    mask = np.zeros((128, 128), dtype=np.float32)
    mask[50:, 30:100] = 1.0
    deck = np.zeros((128, 128), dtype=bool)
    deck[60:64, :] = True
    mask[deck] = 0.0
    return mask, deck


def test_each_failure_mode() -> None:
    mask, deck = _scene()
    glared = add_glare(mask, np.array([[64.0, 100.0, 10.0, 5.0, 0.0]]))
    assert glared[100, 64] == 0.0 and glared[100, 40] == 1.0
    shaded = add_bridge_shadow(mask, deck, 6)
    assert shaded[64:70, 30:100].max() == 0.0 and shaded[70:, 30:100].min() == 1.0
    wide = confuse_banks(mask, 3, widen=True)
    narrow = confuse_banks(mask, 3, widen=False)
    assert wide.sum() > mask.sum() > narrow.sum()
    flips = np.zeros((16, 16), dtype=bool)
    flips[0, 0] = flips[10, 6] = True
    flipped = flip_patches(mask, flips)
    assert flipped[:8, :8].min() == 1.0 and flipped[80:88, 48:56].max() == 0.0
    assert (flipped != mask).sum() == 128


def test_corrupt_mask_is_seeded_and_bounded() -> None:
    mask, deck = _scene()
    outs = [corrupt_mask(mask, deck, np.random.default_rng(s), 1.0) for s in range(10)]
    for out in outs:
        assert out.shape == mask.shape and out.dtype == np.float32
        assert set(np.unique(out).tolist()) <= {0.0, 1.0}
        assert not np.array_equal(out, mask)
    again = corrupt_mask(mask, deck, np.random.default_rng(3), 1.0)
    np.testing.assert_array_equal(again, outs[3])
    np.testing.assert_array_equal(corrupt_mask(mask, deck, np.random.default_rng(0), 0.0), mask)
    with pytest.raises(ValueError, match="severity"):
        corrupt_mask(mask, deck, np.random.default_rng(0), 1.5)
