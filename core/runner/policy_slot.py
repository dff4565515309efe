"""The swap point: the weights that propose, replaced only between two steps.

A retrain produces new weights while a sortie flies. ``offer`` (any thread) parks a
fully loaded network; the loop calls ``swap_pending`` before each proposal, so a step is
never proposed by a half-loaded model and none is lost or doubled. The GRU state is kept
across the swap: retraining freezes the encoder, so the state stays valid (a network
with another encoder config is refused at ``offer``).
"""

from __future__ import annotations

import threading

import numpy as np
import torch

from core.actions import Action
from core.model import RiverNet
from core.runner.types import Proposal


class SwapRefusedError(ValueError):
    """Offered weights that cannot replace the current ones (another architecture)."""


class PolicySlot:
    """Holds the proposing network and its checkpoint id; swaps only when told to."""

    def __init__(self, net: RiverNet, checkpoint_id: int | None = None) -> None:
        self._net = net
        self._checkpoint_id = checkpoint_id
        self._pending: tuple[RiverNet, int | None] | None = None
        self._lock = threading.Lock()

    @property
    def net(self) -> RiverNet:
        """The network proposing now."""
        return self._net

    @property
    def checkpoint_id(self) -> int | None:
        """The store's id of the proposing checkpoint (None when not from the store)."""
        return self._checkpoint_id

    def offer(self, net: RiverNet, checkpoint_id: int | None) -> None:
        """Park ``net`` to propose from the next step on (a later offer replaces it)."""
        if net.cfg != self._net.cfg:
            raise SwapRefusedError(
                f"checkpoint {checkpoint_id} has another architecture than the flying policy"
            )
        net.eval()
        with self._lock:
            self._pending = (net, checkpoint_id)

    @property
    def has_pending(self) -> bool:
        """Whether weights wait to be swapped in."""
        return self._pending is not None

    def swap_pending(self) -> bool:
        """Swap in parked weights, if any (the loop calls this between steps)."""
        with self._lock:
            if self._pending is None:
                return False
            self._net, self._checkpoint_id = self._pending
            self._pending = None
        return True

    def propose(
        self,
        obs: np.ndarray,
        prev_executed: Action,
        h: torch.Tensor | None,
        *,
        greedy: bool,
        generator: torch.Generator,
    ) -> tuple[Proposal, torch.Tensor]:
        """The proposal for ``obs`` given a^e_{t-1} and the GRU state; and the new state."""
        step = self._net.act(obs, prev_executed, h, greedy=greedy, generator=generator)
        proposal = Proposal(
            action=step.action,
            logp=step.logp,
            probs=step.probs,
            reward_estimate=step.reward_estimate,
            checkpoint_id=self._checkpoint_id,
            features=step.h.detach().reshape(-1).numpy(),
        )
        return proposal, step.h
