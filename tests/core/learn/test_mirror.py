"""The left-right mirror: the grid and the actions flip together, and SPAR-Q learns both."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.actions import NOOP, ActionSwitches, describe_action, effective_action
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, build_batch, retrain
from core.learn.mirror import mirror_actions, mirror_obs, mirrored_batch
from core.learn.spar_q import motion_log_probs, motion_of
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import CheckpointMeta

from .buffers import make_buffer

YAW_LEFT = (1, 0, 1, 1)
YAW_RIGHT = (1, 2, 1, 1)


def _net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig(latent_dim=32, policy_hidden=32, reward_hidden=32))


def test_water_on_the_left_is_water_on_the_right() -> None:
    grid = np.zeros((16, 16), dtype=np.float32)
    grid[:, :4] = 1  # the four leftmost columns of every row
    flipped = mirror_obs(torch.from_numpy(grid.reshape(-1))).reshape(16, 16)
    assert float(flipped[:, -4:].sum()) == 64 and float(flipped[:, :-4].sum()) == 0
    obs = torch.rand(2, 3, 256)
    assert torch.equal(mirror_obs(mirror_obs(obs)), obs)  # an involution
    with pytest.raises(ValueError, match="256"):
        mirror_obs(torch.zeros(3, 255))


def test_left_and_right_swap_and_nothing_else_does() -> None:
    acts = torch.tensor([YAW_LEFT, (0, 1, 0, 2), (2, 1, 1, 0), NOOP])
    got = [tuple(int(v) for v in a) for a in mirror_actions(acts)]
    assert got == [YAW_RIGHT, (0, 1, 0, 0), (2, 1, 1, 2), NOOP]
    assert describe_action(got[0]) == "yaw right"
    every = torch.tensor(
        [[a, b, c, d] for a in range(3) for b in range(3) for c in range(3) for d in range(3)]
    )
    assert torch.equal(mirror_actions(mirror_actions(every)), every)
    # The mirror commutes with the switches: mirroring then flying is flying then mirroring.
    sw = ActionSwitches()
    for a in every.tolist():
        m = tuple(int(v) for v in mirror_actions(torch.tensor(a)))
        flown = torch.tensor(effective_action(a, sw))
        assert effective_action(m, sw) == tuple(int(v) for v in mirror_actions(flown))


def test_mirrored_batch_appends_the_mirror_images() -> None:
    b = build_batch(make_buffer(), RiverNetConfig())
    m = mirrored_batch(b)
    n = b.n_episodes
    assert m.n_episodes == 2 * n and m.n_labels == 2 * b.n_labels
    assert torch.equal(m.obs[:n], b.obs) and torch.equal(m.obs[n:], mirror_obs(b.obs))
    assert torch.equal(m.human[n:], mirror_actions(b.human))
    assert torch.equal(m.label_weight[n:], b.label_weight)
    assert m.fingerprint == b.fingerprint


def _one_label_buffer() -> HitlBuffer:
    """One overseer correction: on an asymmetric frame, yaw left (the agent held)."""
    rng = np.random.default_rng(3)
    obs = np.zeros((16, 16), dtype=np.uint8)
    obs[:, :5] = 1
    steps = [
        HitlStep(
            obs=(rng.random(256) < 0.3).astype(np.uint8),
            agent_action=NOOP,
            human_action=None,
            executed_action=NOOP,
            intervened=False,
        )
        for _ in range(4)
    ]
    steps.append(
        HitlStep(
            obs=obs.reshape(-1),
            agent_action=NOOP,
            human_action=YAW_LEFT,
            executed_action=YAW_LEFT,
            intervened=True,
        )
    )
    return HitlBuffer([steps])


@pytest.mark.parametrize("mirror", [True, False])
def test_spar_q_learns_the_mirror_image_of_a_label(mirror: bool) -> None:
    buf = _one_label_buffer()
    cfg = RetrainConfig(epochs=1, steps_per_epoch=60, lr=1e-2, q_mirror=mirror)
    (new, _), stats = retrain((_net(), CheckpointMeta()), buf, Method.SPAR_Q, cfg)
    assert stats.minibatch_steps == (10 if mirror else 5)
    b = mirrored_batch(build_batch(buf, new.cfg))
    sw = new.cfg.switches
    with torch.no_grad():
        z, _ = new.encode(b.obs, b.prev_actions)
        logp = motion_log_probs(new.policy_logits(z), sw)
    right = int(motion_of(torch.tensor(YAW_RIGHT), sw))
    left = int(motion_of(torch.tensor(YAW_LEFT), sw))
    # The mirrored frame (episode 1, last step): yaw right learned only with the mirror.
    gap = float(logp[1, -1, right] - logp[1, -1, left])
    assert (gap > 1.0) if mirror else (gap < 1.0)
    assert float(logp[0, -1, left] - logp[0, -1, right]) > 1.0  # the label itself either way
