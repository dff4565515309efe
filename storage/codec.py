"""How values are laid out in columns: packed patch grids, joint action indices, probabilities."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from core.actions import (
    N_BRANCHES,
    N_CHOICES,
    Action,
    InvalidActionError,
    action_to_index,
    index_to_action,
)
from core.buffer import OBS_BITS
from storage.errors import InvalidRecordError

PACKED_OBS_BYTES = OBS_BITS // 8  # 32
N_BRANCH_PROBS = N_BRANCHES * N_CHOICES  # 12


def pack_obs(obs: np.ndarray | Sequence[int]) -> bytes:
    """The 256-bit patch grid as 32 bytes (np.packbits, row-major, big bit order)."""
    arr = np.asarray(obs)
    if arr.shape != (OBS_BITS,):
        raise InvalidRecordError(f"a patch grid has shape ({OBS_BITS},), got {arr.shape}")
    if arr.size and (arr.min() < 0 or arr.max() > 1):
        raise InvalidRecordError("a patch grid holds 0/1 bits only")
    return np.packbits(arr.astype(np.uint8)).tobytes()


def unpack_obs(packed: bytes) -> np.ndarray:
    """Inverse of ``pack_obs``: a (256,) uint8 array of 0/1."""
    if len(packed) != PACKED_OBS_BYTES:
        raise InvalidRecordError(f"a packed grid is {PACKED_OBS_BYTES} bytes, got {len(packed)}")
    return np.unpackbits(np.frombuffer(packed, dtype=np.uint8))


def encode_action(action: Sequence[int] | np.ndarray, what: str = "action") -> int:
    """Validate a 4-branch action and return its joint index 0..80."""
    try:
        return action_to_index(action)
    except InvalidActionError as exc:
        raise InvalidRecordError(f"{what} is outside the action space: {exc}") from exc


def encode_optional_action(action: Sequence[int] | np.ndarray | None, what: str) -> int | None:
    """``encode_action`` that lets None (no human action) through."""
    return None if action is None else encode_action(action, what)


def decode_action(index: int) -> Action:
    """Joint index back to the 4-tuple."""
    return index_to_action(index)


def decode_optional_action(index: int | None) -> Action | None:
    """``decode_action`` that lets None through."""
    return None if index is None else index_to_action(index)


def encode_branch_probs(probs: Sequence[float] | np.ndarray | None) -> list[float] | None:
    """Per-branch probabilities as 12 floats (branch-major), each in [0, 1]."""
    if probs is None:
        return None
    flat = np.asarray(probs, dtype=np.float64).reshape(-1)
    if flat.shape != (N_BRANCH_PROBS,):
        raise InvalidRecordError(
            f"branch probabilities are {N_BRANCHES}x{N_CHOICES} = {N_BRANCH_PROBS} numbers,"
            f" got {flat.size}"
        )
    if not np.all(np.isfinite(flat)) or flat.min() < 0.0 or flat.max() > 1.0:
        raise InvalidRecordError("branch probabilities must be finite and in [0, 1]")
    return [float(p) for p in flat]


def check_finite(value: float | None, what: str) -> float | None:
    """Refuse NaN/inf, which would silently poison a retrain."""
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v):
        raise InvalidRecordError(f"{what} must be finite, got {value}")
    return v
