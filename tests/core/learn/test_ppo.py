"""PPO's pieces: GAE against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from core.learn.ppo import gae


def test_gae_matches_a_hand_computation() -> None:
    rewards = np.array([1.0, 0.0, 1.0])
    values = np.array([0.5, 0.2, 0.1, 0.3])
    adv, ret = gae(rewards, values, terminated=True, gamma=0.9, lam=0.8)
    # delta_2 = 1 - 0.1; delta_1 = 0.9*0.1 - 0.2; delta_0 = 1 + 0.9*0.2 - 0.5; A = delta + 0.72 A'
    assert adv == pytest.approx([0.68 + 0.72 * (-0.11 + 0.72 * 0.9), -0.11 + 0.72 * 0.9, 0.9])
    assert ret == pytest.approx(adv + values[:3])
    adv_cut, _ = gae(rewards, values, terminated=False, gamma=0.9, lam=0.8)
    # A truncated episode bootstraps from V(s_T) = 0.3.
    assert adv_cut[2] == pytest.approx(1.0 + 0.9 * 0.3 - 0.1)
    with pytest.raises(ValueError, match="entries"):
        gae(rewards, values[:3], terminated=True, gamma=0.9, lam=0.8)
