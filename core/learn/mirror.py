"""Left-right mirror symmetry of a river flight, used to double the labels SPAR-Q learns from.

A river bending left, seen in a mirror, is a river bending right: the camera frame flips
about its vertical axis and every left/right choice swaps (yaw left <-> yaw right, lateral
left <-> lateral right) while vertical and forward/back motions stay. The simulator, the
vehicle and the action switches (``block_backward``, ``first_branch_wins``) are all
symmetric under this flip, so the mirror image of a labelled step is a labelled step of a
river the overseer could equally have flown. Learning both teaches the policy that
symmetry instead of leaving it to the few labels of each side (on the reserved seeds the
learned policy flew unseen rivers better with it: ``bench/results/paper/product_sweep.json``,
the ``no_mirror`` ablation).

The observation is the 16x16 water grid flattened row by row (``core.perception.patchify``:
rows are image rows, columns image columns), so the mirror reverses each row.
"""

from __future__ import annotations

from dataclasses import fields

import torch
from torch import Tensor

from core.learn.batch import HitlBatch

GRID = 16
# Per branch (vertical, yaw, forward/back, lateral): the choice index each maps to.
# Choices are (up, hold, down), (left, hold, right), (forward, hold, back), (left, hold, right).
_MIRROR_CHOICE = torch.tensor([[0, 1, 2], [2, 1, 0], [0, 1, 2], [2, 1, 0]])
_ACTION_FIELDS = frozenset({"prev_actions", "agent", "human", "executed"})


def mirror_obs(obs: Tensor) -> Tensor:
    """(..., 256) water grids flipped left-right (each 16-cell row reversed)."""
    if obs.shape[-1] != GRID * GRID:
        raise ValueError(f"obs must end in {GRID * GRID} cells, got shape {tuple(obs.shape)}")
    return obs.reshape(*obs.shape[:-1], GRID, GRID).flip(-1).reshape(obs.shape)


def mirror_actions(actions: Tensor) -> Tensor:
    """(..., 4) long branch indices with yaw and lateral left/right swapped."""
    branch = torch.arange(actions.shape[-1]).expand_as(actions)
    return _MIRROR_CHOICE[branch, actions]


def mirrored_batch(b: HitlBatch) -> HitlBatch:
    """``b`` with its mirror image appended: 2N episodes, the mirrored ones after the
    originals, every mask and weight repeated (a mirrored label keeps its weight)."""
    parts: dict[str, object] = {}
    for f in fields(HitlBatch):
        value = getattr(b, f.name)
        if f.name == "fingerprint":
            parts[f.name] = value  # the same recorded data: the same lineage
        elif f.name == "obs":
            parts[f.name] = torch.cat([value, mirror_obs(value)])
        elif f.name in _ACTION_FIELDS:
            parts[f.name] = torch.cat([value, mirror_actions(value)])
        else:
            parts[f.name] = torch.cat([value, value])
    return HitlBatch(**parts)  # type: ignore[arg-type]


__all__ = ["mirror_actions", "mirror_obs", "mirrored_batch"]
