"""SPAR-HA's held-out split of the intervened steps and its early stopping.

SPAR-HA alone holds out every 1/``holdout_fraction``-th intervened step of the buffer
(in buffer order) from all its losses, scores -log pi(a^h|s) on them after every epoch
and keeps the heads of the best epoch (``core.learn.retrain``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from core.learn import losses as L
from core.learn.batch import HitlBatch
from core.learn.retrain_types import RetrainStats
from core.model import RiverNet


def holdout_mask(b: HitlBatch, fraction: float) -> Tensor:
    """(N, T) bool: every 1/``fraction``-th valid intervened step, in buffer order.

    Step r (0-based rank among the intervened steps) is held out when
    floor((r + 1) f) > floor(r f): floor(n f) steps, spread evenly over the buffer.
    """
    cand = (b.intervened & b.valid).flatten()
    rank = torch.cumsum(cand.long(), 0) - 1  # rank among the candidates
    f = float(fraction)
    pick = cand & (torch.floor((rank + 1) * f) > torch.floor(rank * f))
    return pick.view_as(b.valid)


class EarlyStop:
    """Keeps the heads of the epoch with the lowest held-out -log pi(a^h|s)."""

    def __init__(
        self,
        net: RiverNet,
        z: Tensor,
        human: Tensor,
        holdout: Tensor,
        patience: int,
        stats: RetrainStats,
    ) -> None:
        self.net, self.z, self.human, self.holdout = net, z, human, holdout
        self.patience, self.stats = patience, stats
        stats.holdout_steps = int(holdout.sum())
        self.best = self._score()
        stats.holdout_nll_before = stats.holdout_nll_kept = self.best
        stats.kept_epoch = 0
        self.best_state = self._state()
        self.since_best = 0

    @torch.no_grad()
    def _score(self) -> float:
        logp = self.net.log_prob(self.net.policy_logits(self.z), self.human)
        return float(L.masked_mean(-logp, self.holdout))

    def _state(self) -> dict[str, Tensor]:
        heads = {
            **self.net.policy_head.state_dict(prefix="p."),
            **self.net.reward_head.state_dict(prefix="r."),
        }
        return {k: v.detach().clone() for k, v in heads.items()}

    def after_epoch(self, epoch: int) -> bool:
        """Score the epoch just done; True when it is time to stop."""
        score = self._score()
        if score < self.best:
            self.best, self.best_state, self.since_best = score, self._state(), 0
            self.stats.holdout_nll_kept, self.stats.kept_epoch = score, epoch
            return False
        self.since_best += 1
        return self.since_best >= self.patience

    def restore_best(self) -> None:
        """Load the kept epoch's heads into the net."""
        st = self.best_state
        self.net.policy_head.load_state_dict({k[2:]: v for k, v in st.items() if k[:2] == "p."})
        self.net.reward_head.load_state_dict({k[2:]: v for k, v in st.items() if k[:2] == "r."})
