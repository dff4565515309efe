"""Every loss against values computed by hand on tiny batches: signs, masks, scaling."""

from __future__ import annotations

import math

import pytest
import torch

from core.learn import losses as L


def t(*rows: list[float]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float32)


def b(*rows: list[int]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.bool)


def softplus(x: float) -> float:
    """-log sigmoid(-x) = log(1 + e^x), by hand."""
    return math.log1p(math.exp(x))


def test_masked_mean_empty_is_attached_zero() -> None:
    x = t([1.0, 2.0]).requires_grad_()
    out = L.masked_mean(x, b([0, 0]))
    assert out.item() == 0.0 and out.requires_grad
    assert L.masked_mean(t([1.0, 2.0, 6.0]), b([1, 0, 1])).item() == pytest.approx(3.5)


def test_spar_p_by_hand_and_mask() -> None:
    logp_h = t([-1.0, -2.0, -0.5]).requires_grad_()
    logp_a = t([-2.0, -1.0, -3.0])
    pref = b([1, 1, 0])  # the third step is not in D_pref: it must not count
    loss = L.spar_p_loss(logp_h, logp_a, pref)
    # -log sigma(1) = log(1 + e^-1), -log sigma(-1) = log(1 + e^1)
    assert loss.item() == pytest.approx((softplus(-1.0) + softplus(1.0)) / 2, abs=1e-6)
    loss.backward()
    assert logp_h.grad is not None
    assert torch.all(logp_h.grad[:, :2] < 0)  # raising log pi(a^h) lowers the loss
    assert logp_h.grad[0, 2] == 0


def test_spar_r_by_hand() -> None:
    r_h, r_a = t([0.5, 0.0]), t([0.0, 2.0])
    loss = L.spar_r_loss(r_h, r_a, b([1, 1]))
    assert loss.item() == pytest.approx((softplus(-0.5) + softplus(2.0)) / 2, abs=1e-6)


def test_reward_to_go_truncates_at_episode_end() -> None:
    r = t([1.0, 2.0, 3.0, 9.0], [4.0, 5.0, 9.0, 9.0])
    in_ep = b([1, 1, 1, 0], [1, 1, 0, 0])  # lengths 3 and 2; padding holds junk
    G = L.reward_to_go(r, in_ep, gamma=0.5, k=2)
    expected = [[1 + 0.5 * 2, 2 + 0.5 * 3, 3.0, 0.0], [4 + 0.5 * 5, 5.0, 0.0, 0.0]]
    torch.testing.assert_close(G, torch.tensor(expected))
    # K >= T: K_t = T - t, the full discounted tail
    G = L.reward_to_go(r[:1], in_ep[:1], gamma=0.5, k=5)
    torch.testing.assert_close(G[0, :3], torch.tensor([1 + 1 + 0.75, 2 + 1.5, 3.0]))
    assert L.reward_to_go(r[:1], in_ep[:1], gamma=0.9, k=1)[0, :3].tolist() == [1.0, 2.0, 3.0]


def test_standardise_per_episode() -> None:
    G = t([1.0, 2.0, 3.0], [10.0, 10.0, 500.0])
    mask = b([1, 1, 1], [1, 1, 0])
    A = L.standardise_per_episode(G, mask, eps=0.0 + 1e-12)
    s = math.sqrt(2 / 3)  # population std of 1, 2, 3
    torch.testing.assert_close(A[0], torch.tensor([-1 / s, 0.0, 1 / s]))
    # a constant episode gives zeros (not NaN); the masked 500 neither counts nor leaks
    assert A[1].tolist() == [0.0, 0.0, 0.0]
    # per episode, not per batch: scaling one episode leaves the other unchanged
    A2 = L.standardise_per_episode(torch.stack([G[0], G[1] * 7]), mask)
    torch.testing.assert_close(A2[0], A[0])


def test_categorical_kl_sums_branches() -> None:
    logits = torch.zeros(1, 1, 4, 3)
    ref = torch.zeros(1, 1, 4, 3)
    ref[0, 0, 1] = torch.tensor([math.log(2.0), 0.0, 0.0])  # ref yaw = (1/2, 1/4, 1/4)
    # KL(uniform || (1/2, 1/4, 1/4)) = 1/3 (ln(2/3) + 2 ln(4/3))
    by_hand = (math.log(2 / 3) + 2 * math.log(4 / 3)) / 3
    assert L.categorical_kl(logits, ref).item() == pytest.approx(by_hand, abs=1e-6)
    ref[0, 0, 3] = ref[0, 0, 1]
    assert L.categorical_kl(logits, ref).item() == pytest.approx(2 * by_hand, abs=1e-6)
    assert L.categorical_kl(ref, ref).item() == pytest.approx(0.0, abs=1e-7)


def test_categorical_kl_is_per_step_over_any_leading_shape() -> None:
    # (N, T, 4, 3) -> (N, T): one KL per step, never summed across steps
    ref = torch.zeros(2, 3, 4, 3)
    ref[1, 2, 0] = torch.tensor([math.log(2.0), 0.0, 0.0])
    one = (math.log(2 / 3) + 2 * math.log(4 / 3)) / 3  # KL(uniform || (1/2, 1/4, 1/4))
    kl = L.categorical_kl(torch.zeros(2, 3, 4, 3), ref)
    assert kl.shape == (2, 3)
    torch.testing.assert_close(kl, torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, one]]))
    # a single state (4, 3): the branches' sum, a scalar
    single = L.categorical_kl(torch.zeros(4, 3), ref[1, 2])
    assert single.shape == () and single.item() == pytest.approx(one, abs=1e-6)


def _focops_inputs() -> tuple[torch.Tensor, ...]:
    logp = t([-1.0, -1.0 + math.log(2.0), -1.0])  # rho = 1, 2, 1
    ref = t([-1.0, -1.0, -1.0])
    kl = t([0.01, 0.02, 0.1])
    adv = t([1.0, -1.0, 3.0])
    return logp, ref, kl, adv


def test_focops_per_state_gate_by_hand() -> None:
    logp, ref, kl, adv = _focops_inputs()
    loss = L.focops_loss(logp, ref, kl, adv, b([1, 1, 1]), eta=0.05, lam=2.0)
    # gate (1, 1, 0): (0.01 - 1*1/2) + (0.02 - 2*(-1)/2) + 0, over 3 steps
    assert loss.item() == pytest.approx((-0.49 + 1.02) / 3, abs=1e-6)
    gate = L.focops_gate(kl, b([1, 1, 1]), 0.05)
    assert gate.tolist() == [[1.0, 1.0, 0.0]]


def test_focops_batch_mean_gate_by_hand() -> None:
    logp, ref, kl, adv = _focops_inputs()
    mask = b([1, 1, 1])
    # batch-mean KL = 0.13 / 3 = 0.0433 <= 0.05: every state is open, even KL = 0.1
    loss = L.focops_loss(logp, ref, kl, adv, mask, eta=0.05, lam=2.0, batch_mean_gate=True)
    assert loss.item() == pytest.approx((-0.49 + 1.02 + (0.1 - 1.5)) / 3, abs=1e-6)
    # eta = 0.04 < 0.0433: the batch gate shuts everything, the per-state one does not
    shut = L.focops_loss(logp, ref, kl, adv, mask, eta=0.04, lam=2.0, batch_mean_gate=True)
    assert shut.item() == 0.0
    per_state = L.focops_loss(logp, ref, kl, adv, mask, eta=0.04, lam=2.0)
    assert per_state.item() == pytest.approx((-0.49 + 1.02) / 3, abs=1e-6)


def test_focops_mask_and_sign() -> None:
    logp, ref, kl, adv = _focops_inputs()
    logp = logp.clone().requires_grad_()
    # the second step is intervened (m = 1): it must not contribute
    loss = L.focops_loss(logp, ref, kl, adv, b([1, 0, 1]), eta=0.05, lam=2.0)
    assert loss.item() == pytest.approx(-0.49 / 2, abs=1e-6)
    loss.backward()
    assert logp.grad is not None
    assert logp.grad[0, 0] < 0  # positive advantage: raising log pi lowers the loss
    assert logp.grad[0, 1] == 0 and logp.grad[0, 2] == 0  # masked, and gated (KL > eta)


def test_spar_h_is_the_weighted_sum() -> None:
    assert L.spar_h_loss(torch.tensor(0.7), torch.tensor(-0.2), alpha=0.5).item() == (
        pytest.approx(0.6)
    )


def test_spar_d_by_hand() -> None:
    loss = L.spar_d_loss(t([-1.0]), t([-2.0]), t([-1.5]), t([-1.5]), b([1]), beta=2.0)
    # margin = (-1 + 1.5) - (-2 + 1.5) = 1, scaled by beta = 2
    assert loss.item() == pytest.approx(softplus(-2.0), abs=1e-6)
    # against itself as reference every pair scores log 2 whatever the logits
    same = L.spar_d_loss(t([-1.0]), t([-2.0]), t([-1.0]), t([-2.0]), b([1]), beta=1.0)
    assert same.item() == pytest.approx(math.log(2.0), abs=1e-6)


def test_iwr_weights_and_loss_by_hand() -> None:
    m, valid = b([1, 0, 0, 0]), b([1, 1, 1, 1])
    assert L.iwr_weights(m, valid).tolist() == [[3.0, 1.0, 1.0, 1.0]]
    logp = t([-1.0, -2.0, -3.0, -4.0])
    assert L.iwr_loss(logp, m, valid).item() == pytest.approx((3 * 1 + 2 + 3 + 4) / 4)
    # an excluded step drops out of both the count and the loss
    valid = b([1, 1, 1, 0])
    assert L.iwr_weights(m, valid).tolist() == [[2.0, 1.0, 1.0, 0.0]]
    assert L.iwr_loss(logp, m, valid).item() == pytest.approx((2 * 1 + 2 + 3) / 3)
    # all intervened: the ratio would be 0; weights stay 1
    assert L.iwr_weights(b([1, 1]), b([1, 1])).tolist() == [[1.0, 1.0]]


def test_hg_dagger_only_takeovers() -> None:
    loss = L.hg_dagger_loss(t([-1.0, -5.0, -2.0]), b([1, 0, 1]))
    assert loss.item() == pytest.approx(1.5)


def test_coach_by_hand_and_sign() -> None:
    f = L.coach_feedback(b([1, 0, 0]), zeta=0.1)
    torch.testing.assert_close(f, t([-1.0, 0.1, 0.1]))
    logp = t([-1.0, -2.0, -3.0]).requires_grad_()
    loss = L.coach_loss(logp, f, b([1, 1, 1]))
    assert loss.item() == pytest.approx(-(1.0 - 0.2 - 0.3) / 3, abs=1e-6)
    loss.backward()
    assert logp.grad is not None
    assert logp.grad[0, 0] > 0  # negative feedback pushes log pi(a^a) down
    assert logp.grad[0, 1] < 0  # weak positive pushes it up


def test_focops_far_off_shut_state_stays_finite() -> None:
    # a state the policy moved far from the reference: huge ratio, KL above eta
    logp = t([-1.0, 200.0]).requires_grad_()
    ref, kl, adv = t([-1.0, -1.0]), t([0.0, 5.0]), t([1.0, 1.0])
    loss = L.focops_loss(logp, ref, kl, adv, b([1, 1]), eta=0.05, lam=1.0)
    assert loss.item() == pytest.approx(-0.5)  # only the open state: (0 - 1 * 1) / 2
    loss.backward()
    assert logp.grad is not None and torch.isfinite(logp.grad).all()


def test_standardise_each_episode_alone_with_eps_added_to_the_std() -> None:
    # Two episodes of different spread, one step long, and a near-constant one: each is
    # standardised over its own masked steps, padding is 0, and eps is added to the std.
    G = t([0.0, 2e-8, 9.0, 9.0], [4.0, 8.0, 0.0, 0.0], [5.0, 1.0, 1.0, 1.0])
    mask = b([1, 1, 0, 0], [1, 1, 0, 0], [1, 0, 0, 0])
    A = L.standardise_per_episode(G, mask, eps=1e-8)
    assert torch.isfinite(A).all()
    torch.testing.assert_close(A[0], torch.tensor([-0.5, 0.5, 0.0, 0.0]))  # std 1e-8 + eps
    torch.testing.assert_close(A[1], torch.tensor([-1.0, 1.0, 0.0, 0.0]), atol=1e-6, rtol=0)
    assert A[2].tolist() == [0.0, 0.0, 0.0, 0.0]  # one step: A = 0, the rest is padding
    doubled = L.standardise_per_episode(G.double(), mask, eps=1e-8)
    assert doubled.dtype == torch.float64


def test_iwr_weights_are_the_approved_to_intervened_ratio() -> None:
    m, valid = b([1, 1, 0, 0, 0, 0, 0, 0]), b([1, 1, 1, 1, 1, 1, 1, 1])
    assert L.iwr_weights(m, valid).tolist() == [[3.0, 3.0, 1, 1, 1, 1, 1, 1]]  # 6 / 2
    assert L.iwr_weights(b([0, 0]), b([1, 1])).tolist() == [[1.0, 1.0]]  # none intervened


def test_spar_ha_is_the_anchor_plus_spar_p_plus_weighted_focops() -> None:
    logp_e = t([-1.0, -2.0, -3.0, -4.0]).requires_grad_()
    m, valid = b([1, 0, 0, 0]), b([1, 1, 1, 0])
    # The anchor is IWR's loss. Weights over the 3 valid steps: 2 approved / 1 intervened
    # = 2 on the intervened one
    anchor = L.iwr_loss(logp_e, m, valid)
    assert anchor.item() == pytest.approx((2 * 1 + 2 + 3) / 3)
    anchor.backward()
    assert logp_e.grad is not None
    assert logp_e.grad[0].tolist() == pytest.approx([-2 / 3, -1 / 3, -1 / 3, 0.0])
    total = L.spar_ha_loss(torch.tensor(1.5), torch.tensor(0.25), torch.tensor(-2.0), 0.5)
    assert total.item() == pytest.approx(1.5 + 0.25 + 0.5 * -2.0)


def test_the_focops_gate_is_a_float_mask_open_at_exactly_eta() -> None:
    kl = t([0.25, 0.5, 0.75]).requires_grad_()
    mask = b([1, 1, 1])
    per_state = L.focops_gate(kl, mask, eta=0.5)
    assert per_state.dtype == torch.float32 and not per_state.requires_grad
    assert per_state.tolist() == [[1.0, 1.0, 0.0]]  # KL == eta still passes
    batch = L.focops_gate(kl, mask, eta=0.5, batch_mean=True)  # mean KL is exactly 0.5
    assert batch.dtype == torch.float32 and batch.tolist() == [[1.0, 1.0, 1.0]]
    assert L.focops_gate(kl.double(), mask, eta=0.5).dtype == torch.float64
