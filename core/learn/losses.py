"""The HITL losses, one small pure function each, reading like the paper's equations.

Every function takes padded per-episode tensors of shape (N, T) (N episodes, T steps)
and a bool mask saying which steps the loss applies to, and returns a scalar. Sums in
the paper are taken as masked means here, so the step size does not grow with the
buffer; an empty mask gives an exact 0 that is still attached to the graph.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

# exp(20) ~ 5e8: far beyond any ratio inside the trust region, still finite in float32.
MAX_LOG_RATIO = 20.0


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``x`` over ``mask``; 0 (attached to the graph) when the mask is empty."""
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def categorical_kl(logits: Tensor, ref_logits: Tensor) -> Tensor:
    """KL(pi || pi_ref) (N, T) of a product of categoricals = sum of the per-branch KLs."""
    logp, ref_logp = F.log_softmax(logits, -1), F.log_softmax(ref_logits, -1)  # (N, T, 4, 3)
    return (logp.exp() * (logp - ref_logp)).sum((-1, -2))  # (N, T)


def spar_p_loss(logp_h: Tensor, logp_a: Tensor, pref: Tensor) -> Tensor:
    """SPAR-P, Eq. (spar-p): -sum_{D_pref} log sigma(log pi(a^h|s) - log pi(a^a|s))."""
    return masked_mean(-F.logsigmoid(logp_h - logp_a), pref)


def spar_r_loss(r_h: Tensor, r_a: Tensor, pref: Tensor) -> Tensor:
    """SPAR-R, Eq. (spar-r): -sum_{D_pref} log sigma(R_phi(s, a^h) - R_phi(s, a^a))."""
    return masked_mean(-F.logsigmoid(r_h - r_a), pref)


def reward_to_go(rewards: Tensor, in_episode: Tensor, gamma: float, k: int) -> Tensor:
    """Eq. (rtg): G_t = sum_{j < K_t} gamma^j r_{t+j}, K_t = min(K, T - t), per episode.

    Steps outside ``in_episode`` (padding, excluded steps) count as zero reward, which
    truncates every sum at the episode's end.
    """
    r = rewards * in_episode.to(rewards.dtype)  # (N, T)
    T = r.shape[1]
    padded = F.pad(r, (0, k - 1))  # (N, T + K - 1)
    return sum((gamma**j) * padded[:, j : j + T] for j in range(k))  # type: ignore[return-value]


def standardise_per_episode(values: Tensor, mask: Tensor, eps: float = 1e-8) -> Tensor:
    """Eq. (rtg): A_t = (G_t - mean_ep G) / (std_ep G + eps) over each episode's masked steps.

    Population std (an episode with one masked step gets A = 0, not NaN); 0 off the mask.
    """
    m = mask.to(values.dtype)  # (N, T)
    n = m.sum(1, keepdim=True).clamp(min=1.0)  # (N, 1)
    mean = (values * m).sum(1, keepdim=True) / n
    std = (((values - mean) ** 2 * m).sum(1, keepdim=True) / n).sqrt()
    return (values - mean) / (std + eps) * m


def focops_gate(kl: Tensor, mask: Tensor, eta: float, batch_mean: bool = False) -> Tensor:
    """The FOCOPS indicator 1{KL_t <= eta}: per state (the paper) or on the batch-mean KL
    (the authors' code). Non-differentiable, returned as a detached float mask (N, T)."""
    kl = kl.detach()
    if batch_mean:
        open_ = masked_mean(kl, mask) <= eta
        return (mask & open_).to(kl.dtype)
    return (mask & (kl <= eta)).to(kl.dtype)


def focops_loss(
    logp: Tensor,
    logp_ref: Tensor,
    kl: Tensor,
    adv: Tensor,
    mask: Tensor,
    eta: float,
    lam: float,
    batch_mean_gate: bool = False,
) -> Tensor:
    """Eqs. (ratio), (focops_loss): E[1{KL_t <= eta} (KL_t - rho_t A_t / lambda)] on ``mask``.

    rho_t = exp(log pi(a^e_t|s_t) - log pi_0(a^e_t|s_t)); ``adv`` is treated as a constant.
    The log-ratio is capped at ``MAX_LOG_RATIO`` and shut states are selected out, not
    multiplied by 0, so a far-off ungated state cannot turn 0 * inf into NaN.
    """
    rho = torch.exp((logp - logp_ref.detach()).clamp(max=MAX_LOG_RATIO))  # (N, T)
    gate = focops_gate(kl, mask, eta, batch_mean_gate) > 0  # (N, T)
    term = torch.where(gate, kl - rho * adv.detach() / lam, torch.zeros_like(kl))
    return masked_mean(term, mask)


def spar_h_loss(spar_p: Tensor, focops: Tensor, alpha: float) -> Tensor:
    """SPAR-H, Eq. (spar-h): L_SPAR-P (on m=1) + alpha * L_FOCOPS^{R_phi} (on m=0)."""
    return spar_p + alpha * focops


def spar_d_loss(
    logp_h: Tensor,
    logp_a: Tensor,
    ref_logp_h: Tensor,
    ref_logp_a: Tensor,
    pref: Tensor,
    beta: float,
) -> Tensor:
    """SPAR-D (DPO): -sum log sigma(beta [Delta(s, a^h) - Delta(s, a^a)]) on D_pref,
    Delta(s, a) = log pi(a|s) - log pi_ref(a|s)."""
    margin = (logp_h - ref_logp_h.detach()) - (logp_a - ref_logp_a.detach())
    return masked_mean(-F.logsigmoid(beta * margin), pref)


def iwr_weights(intervened: Tensor, valid: Tensor) -> Tensor:
    """IWR weights (N, T): n(m=0) / n(m=1) on intervened steps, 1 on the others, 0 off
    ``valid``. With no approved step the ratio would be 0, so intervened steps keep 1."""
    m1, m0 = intervened & valid, ~intervened & valid
    n1, n0 = int(m1.sum()), int(m0.sum())
    up = n0 / n1 if n1 and n0 else 1.0
    return m1.float() * up + m0.float()


def iwr_loss(logp_e: Tensor, intervened: Tensor, valid: Tensor) -> Tensor:
    """IWR: mean_t w_t * l_BC(pi(.|s_t), a_t) with a_t = a^e (a^h where m=1), weights above.
    Also SPAR-HA's anchor (``spar_ha_loss``)."""
    return masked_mean(-logp_e * iwr_weights(intervened, valid), valid)


def hg_dagger_loss(logp_h: Tensor, takeover: Tensor) -> Tensor:
    """HG-DAgger: mean over {t : m_t = 1} of l_BC(pi(.|s_t), a^h_t) = -log pi(a^h_t|s_t)."""
    return masked_mean(-logp_h, takeover)


def coach_feedback(intervened: Tensor, zeta: float) -> Tensor:
    """COACH labels f_t (N, T): -1 where the overseer intervened, zeta elsewhere."""
    return torch.where(intervened, -1.0, zeta)


def coach_loss(logp_a: Tensor, f: Tensor, valid: Tensor) -> Tensor:
    """COACH: theta += alpha f_t grad log pi(a^a_t|s_t), i.e. minimise -mean f_t log pi(a^a_t)."""
    return masked_mean(-f.detach() * logp_a, valid)


def spar_ha_loss(anchor: Tensor, spar_p: Tensor, focops: Tensor, alpha: float) -> Tensor:
    """SPAR-HA (anchored SPAR-H, the product default; not in the paper):

        L_HA = L_anchor (all valid steps) + L_SPAR-P (D_pref: m=1, a^h != a^a)
               + alpha * L_FOCOPS^{R_phi} (m=0),

    where the anchor is IWR's loss, ``iwr_loss``: it keeps the approved actions likely and
    pulls the policy to a^h where the overseer intervened, and it is never gated, so it
    still holds where the FOCOPS gate has shut. Minimised until the held-out
    -log pi(a^h|s) on a split of the buffer's own interventions stops falling (early
    stopping, in ``retrain``).
    """
    return anchor + spar_p + alpha * focops
