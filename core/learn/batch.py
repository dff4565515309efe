"""A typed, padded batch of the whole HITL buffer, one row per episode.

Excluded steps stay in the sequences (the GRU must see them to carry its state) but
are left out of every loss through ``valid``. Actions handed to losses are
canonicalised under the checkpoint's switches (``core.model.canonical_actions``); the
GRU input keeps the previous executed action exactly as recorded, as the runner fed it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from core.actions import NOOP
from core.buffer import HitlBuffer
from core.model import RiverNetConfig, canonical_actions


class EmptyBufferError(ValueError):
    """A buffer with no step that retraining could use."""


@dataclass(frozen=True)
class HitlBatch:
    """The cumulative buffer D as padded tensors; N episodes, T = longest episode."""

    obs: Tensor  # (N, T, 256) float 0/1
    prev_actions: Tensor  # (N, T, 4) long, a^e_{t-1} as recorded, the no-op at t = 0
    agent: Tensor  # (N, T, 4) long, a^a (canonical)
    human: Tensor  # (N, T, 4) long, a^h (canonical; a^a where the overseer approved)
    executed: Tensor  # (N, T, 4) long, a^e (canonical)
    intervened: Tensor  # (N, T) bool, m_t
    label: Tensor  # (N, T) float, recorded evaluative label f_t (0 = none)
    in_episode: Tensor  # (N, T) bool, a real step (not padding)
    valid: Tensor  # (N, T) bool, a real step that is not excluded
    pref: Tensor  # (N, T) bool, valid and in D_pref (Eq. pref_dataset)
    fingerprint: str  # sha256 over the recorded data, for the checkpoint's lineage
    # Answered queries (``core.buffer.HitlStep.demonstrated``): valid steps whose a^h the
    # overseer chose with the proposal hidden; m_t = 0 there. The paper's seven methods
    # read m_t only, so they learn from interventions exactly as the paper does.
    demonstrated: Tensor  # (N, T) bool
    label_weight: Tensor  # (N, T) float, HitlStep.label_weight on valid steps, else 0

    @property
    def n_episodes(self) -> int:
        """Number of episodes (rows)."""
        return int(self.obs.shape[0])

    @property
    def n_steps(self) -> int:
        """Steps used by the losses (excluded steps not counted)."""
        return int(self.valid.sum())

    @property
    def n_interventions(self) -> int:
        """Valid steps with m_t = 1."""
        return int((self.intervened & self.valid).sum())

    @property
    def n_preferences(self) -> int:
        """|D_pref| among valid steps."""
        return int(self.pref.sum())

    @property
    def n_demonstrations(self) -> int:
        """Valid answered queries."""
        return int(self.demonstrated.sum())

    @property
    def n_labels(self) -> int:
        """Valid interventions plus valid answered queries."""
        return self.n_interventions + self.n_demonstrations


def build_batch(buffer: HitlBuffer, cfg: RiverNetConfig) -> HitlBatch:
    """Pad ``buffer`` into a ``HitlBatch``; raise ``EmptyBufferError`` if nothing is usable."""
    episodes = [e for e in buffer.episodes if e]
    if not episodes:
        raise EmptyBufferError("the HITL buffer holds no step; nothing to retrain on")
    N, T = len(episodes), max(len(e) for e in episodes)
    obs = np.zeros((N, T, cfg.obs_dim), dtype=np.float32)
    acts = np.full((4, N, T, cfg.n_branches), NOOP, dtype=np.int64)  # prev, a^a, a^h, a^e
    flags = np.zeros((4, N, T), dtype=bool)  # m, in_episode, excluded, pref
    label = np.zeros((N, T), dtype=np.float32)
    demonstrated = np.zeros((N, T), dtype=bool)
    weight = np.zeros((N, T), dtype=np.float32)
    for i, ep in enumerate(episodes):
        n = len(ep)
        obs[i, :n] = np.stack([s.obs for s in ep])
        acts[1, i, :n] = [s.agent_action for s in ep]
        acts[2, i, :n] = [s.human_action or s.agent_action for s in ep]
        acts[3, i, :n] = [s.executed_action for s in ep]
        acts[0, i, 1:n] = acts[3, i, : n - 1]
        flags[0, i, :n] = [s.intervened for s in ep]
        flags[1, i, :n] = True
        flags[2, i, :n] = [s.excluded for s in ep]
        flags[3, i, :n] = [s.is_preference for s in ep]
        label[i, :n] = [s.label for s in ep]
        demonstrated[i, :n] = [s.demonstrated for s in ep]
        weight[i, :n] = [s.label_weight for s in ep]
    valid = flags[1] & ~flags[2]
    if not valid.any():
        raise EmptyBufferError(f"all {int(flags[1].sum())} steps of the buffer are excluded")
    h = hashlib.sha256()
    for arr in (obs, acts, flags, label):
        h.update(np.ascontiguousarray(arr).tobytes())
    if demonstrated.any():  # buffers without queries keep the fingerprints they had
        for arr in (demonstrated, weight):
            h.update(np.ascontiguousarray(arr).tobytes())
    weight = np.where(valid, weight, 0.0).astype(np.float32)
    a = torch.from_numpy(acts)
    return HitlBatch(
        obs=torch.from_numpy(obs),
        prev_actions=a[0],
        agent=canonical_actions(a[1], cfg),
        human=canonical_actions(a[2], cfg),
        executed=canonical_actions(a[3], cfg),
        intervened=torch.from_numpy(flags[0]),
        label=torch.from_numpy(label),
        in_episode=torch.from_numpy(flags[1]),
        valid=torch.from_numpy(valid),
        pref=torch.from_numpy(flags[3] & valid),
        fingerprint=h.hexdigest(),
        demonstrated=torch.from_numpy(demonstrated & valid),
        label_weight=torch.from_numpy(weight),
    )
