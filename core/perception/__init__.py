"""Perception: from a water mask (simulated truth or a segmenter) to the policy's patch grid."""

from core.perception.patchify import GRID, MASK_SIZE, PATCH, patchify_mask

__all__ = ["GRID", "MASK_SIZE", "PATCH", "patchify_mask"]
