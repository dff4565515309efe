"""RiverNet shapes, the switch masking, log-probs and the numpy fast path."""

from __future__ import annotations

import copy
from typing import cast

import numpy as np
import pytest
import torch

from core.actions import ActionSwitches, InvalidActionError
from core.model import RiverNet, RiverNetConfig, canonical_actions
from core.model.config import ConfigError


@pytest.fixture
def net() -> RiverNet:
    torch.manual_seed(0)
    return RiverNet(RiverNetConfig())


def _batch(B: int = 2, T: int = 5, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 2, (B, T, 256), generator=g).float()
    prev = torch.randint(0, 3, (B, T, 4), generator=g)
    prev[:, 0] = 1
    return obs, prev


def test_shapes(net: RiverNet) -> None:
    obs, prev = _batch()
    z, h = net.encode(obs, prev)
    assert z.shape == (2, 5, 64) and h.shape == (1, 2, 64)
    logits = net.policy_logits(z)
    assert logits.shape == (2, 5, 4, 3)
    actions = torch.ones(2, 5, 4, dtype=torch.long)
    assert net.log_prob(logits, actions).shape == (2, 5)
    assert net.reward(z, actions).shape == (2, 5)
    assert isinstance(net.encoder, torch.nn.GRU) and net.encoder.input_size == 260


def test_sizes_configurable() -> None:
    net = RiverNet(RiverNetConfig(latent_dim=16, policy_hidden=8, reward_hidden=4))
    obs, prev = _batch()
    z, _ = net.encode(obs, prev)
    assert z.shape == (2, 5, 16)
    assert net.reward(z, prev).shape == (2, 5)


def test_bad_config_refused() -> None:
    with pytest.raises(ConfigError, match="latent_dim"):
        RiverNetConfig(latent_dim=0)
    with pytest.raises(ConfigError, match="MultiDiscrete"):
        RiverNetConfig(n_choices=4)


def test_joint_log_prob_is_sum_of_branches(net: RiverNet) -> None:
    logits = torch.tensor([[0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [3.0, 0.0, -1.0], [0.5, 0.0, 0.0]])
    a = torch.tensor([2, 0, 1, 0])
    by_hand = sum(float(torch.log_softmax(logits[b], -1)[a[b]]) for b in range(4))
    assert net.log_prob(logits, a).item() == pytest.approx(by_hand, abs=1e-6)


def test_scoring_from_shared_pieces_equals_the_one_call_forms(net: RiverNet) -> None:
    """A retrain builds log_softmax once per step and the reward inputs once per retrain."""
    obs, prev = _batch(2, 6, seed=3)
    z, _ = net.encode(obs, prev)
    logits = net.policy_logits(z)
    actions = torch.randint(0, 3, (2, 6, 4), generator=torch.Generator().manual_seed(4))
    branch_logp = torch.log_softmax(logits, -1)
    assert torch.equal(RiverNet.joint_log_prob(branch_logp, actions), net.log_prob(logits, actions))
    x = net.reward_input(z, actions)
    assert x.shape == (2, 6, 64 + 12)
    assert torch.equal(x[..., 64:].reshape(2, 6, 4, 3).argmax(-1), actions)  # one-hot per branch
    assert torch.equal(net.reward_of(x), net.reward(z, actions))


def test_block_backward_masks_back_logit(net: RiverNet) -> None:
    obs, prev = _batch()
    z, _ = net.encode(obs, prev)
    probs = net.policy_logits(z).softmax(-1)
    assert torch.all(probs[..., 2, 2] == 0)  # longitudinal 'back'
    assert torch.all(probs[..., 0, 2] > 0)  # vertical 'down' untouched
    free = RiverNet(RiverNetConfig(switches=ActionSwitches(block_backward=False)))
    assert torch.all(free.policy_logits(z).softmax(-1)[..., 2, 2] > 0)


def test_canonical_actions_never_scores_masked_logit(net: RiverNet) -> None:
    a = torch.tensor([[1, 1, 2, 1], [0, 2, 0, 2]])
    c = canonical_actions(a, net.cfg)
    assert c.tolist() == [[1, 1, 1, 1], [0, 2, 0, 2]]
    z, _ = net.encode(*_batch(1, 2))
    logp = net.log_prob(net.policy_logits(z), c.unsqueeze(0))
    assert torch.all(logp > -50)
    free = RiverNetConfig(switches=ActionSwitches(block_backward=False))
    assert canonical_actions(a, free).tolist() == a.tolist()


def test_reward_depends_on_action(net: RiverNet) -> None:
    z, _ = net.encode(*_batch(1, 1))
    r1 = net.reward(z, torch.tensor([[[0, 1, 1, 1]]]))
    r2 = net.reward(z, torch.tensor([[[2, 1, 1, 1]]]))
    assert not torch.allclose(r1, r2)


def test_act_matches_torch_path(net: RiverNet) -> None:
    obs, prev = _batch(1, 6, seed=3)
    with torch.no_grad():
        z, _ = net.encode(obs, prev)
        logits = net.policy_logits(z)
    h = None
    for t in range(6):
        step = net.act(obs[0, t].numpy().astype(np.int8), tuple(prev[0, t].tolist()), h)
        h = step.h
        assert h.shape == (1, 1, 64)
        np.testing.assert_allclose(h[0, 0].numpy(), z[0, t].numpy(), atol=1e-5)
        np.testing.assert_allclose(step.probs, logits[0, t].softmax(-1).numpy(), atol=1e-5)
        a = torch.tensor(step.action).view(1, 1, 4)
        with torch.no_grad():
            assert step.logp == pytest.approx(
                net.log_prob(logits[:, t : t + 1], a).item(), abs=1e-4
            )
            r = net.reward(z[:, t : t + 1], a).item()
        assert step.reward_estimate == pytest.approx(r, abs=1e-5)
        assert step.action[2] != 2  # never proposes the blocked motion


def test_act_greedy_and_seeded(net: RiverNet) -> None:
    obs = np.zeros(256, dtype=np.uint8)
    g = net.act(obs, (1, 1, 1, 1), greedy=True)
    assert g.action == tuple(int(i) for i in g.probs.argmax(-1))
    s1 = net.act(obs, (1, 1, 1, 1), generator=torch.Generator().manual_seed(7))
    s2 = net.act(obs, (1, 1, 1, 1), generator=torch.Generator().manual_seed(7))
    assert s1.action == s2.action and s1.logp == s2.logp


def test_act_sampling_follows_probs(net: RiverNet) -> None:
    obs = np.ones(256, dtype=np.uint8)
    gen = torch.Generator().manual_seed(0)
    counts = np.zeros((4, 3))
    n = 3000
    for _ in range(n):
        step = net.act(obs, (1, 1, 1, 1), generator=gen)
        counts[np.arange(4), step.action] += 1
    np.testing.assert_allclose(counts / n, step.probs, atol=0.04)


def test_act_sees_weight_updates(net: RiverNet) -> None:
    obs = np.ones(256, dtype=np.uint8)
    before = net.act(obs, (1, 1, 1, 1)).probs
    with torch.no_grad():
        cast(torch.nn.Linear, net.policy_head[2]).bias.add_(torch.arange(12.0))
    after = net.act(obs, (1, 1, 1, 1)).probs
    assert not np.allclose(before, after)
    clone = copy.deepcopy(net)
    with torch.no_grad():
        cast(torch.nn.Linear, clone.policy_head[2]).bias.zero_()
    np.testing.assert_allclose(net.act(obs, (1, 1, 1, 1)).probs, after)
    assert not np.allclose(clone.act(obs, (1, 1, 1, 1)).probs, after)


def test_act_bad_input(net: RiverNet) -> None:
    with pytest.raises(ValueError, match="256"):
        net.act(np.zeros(10), (1, 1, 1, 1))
    with pytest.raises(InvalidActionError):
        net.act(np.zeros(256), (1, 1, 3, 1))
    with pytest.raises(ValueError, match="h must"):
        net.act(np.zeros(256), (1, 1, 1, 1), h=torch.zeros(1, 1, 3))


def test_act_without_block_backward_can_propose_back() -> None:
    torch.manual_seed(0)
    free = RiverNet(RiverNetConfig(switches=ActionSwitches(block_backward=False)))
    obs = np.zeros(256, dtype=np.uint8)
    gen = torch.Generator().manual_seed(1)
    backs = sum(free.act(obs, (1, 1, 1, 1), generator=gen).action[2] == 2 for _ in range(300))
    assert backs > 30  # about a third of the proposals
    z, _ = free.encode(torch.zeros(1, 1, 256), torch.ones(1, 1, 4, dtype=torch.long))
    with torch.no_grad():
        expected = free.policy_logits(z)[0, 0].softmax(-1).numpy()
    np.testing.assert_allclose(free.act(obs, (1, 1, 1, 1)).probs, expected, atol=1e-5)


def test_act_follows_load_state_dict(net: RiverNet) -> None:
    obs = np.ones(256, dtype=np.uint8)
    before = net.act(obs, (1, 1, 1, 1), greedy=True)
    torch.manual_seed(5)
    other = RiverNet()
    net.load_state_dict(other.state_dict())  # a hot swap into the running net
    after = net.act(obs, (1, 1, 1, 1), greedy=True)
    np.testing.assert_allclose(after.probs, other.act(obs, (1, 1, 1, 1)).probs, atol=1e-6)
    assert not np.allclose(before.probs, after.probs)
