"""The paper's patch rule: 128x128 mask -> 8x8 patches, stride 8 -> 16x16 water grid."""

from __future__ import annotations

from typing import Final

import numpy as np

MASK_SIZE: Final = 128
PATCH: Final = 8
GRID: Final = MASK_SIZE // PATCH  # 16
PIXEL_WATER_THRESHOLD: Final = 0.5
PATCH_WATER_FRACTION: Final = 0.5


def patchify_mask(mask: np.ndarray) -> np.ndarray:
    """Return the (16, 16) bool grid of a (128, 128) mask.

    A pixel is water at >= 0.5; a patch is water when strictly more than half of its
    64 pixels are water (ARCHITECTURE.md). Accepts float masks in [0, 1], bool or uint8
    masks with 0/1 values.
    """
    m = np.asarray(mask)
    if m.shape != (MASK_SIZE, MASK_SIZE):
        raise ValueError(f"mask must be {MASK_SIZE}x{MASK_SIZE}, got shape {m.shape}")
    if m.dtype == np.bool_:
        water = m
    elif m.dtype == np.uint8 and m.max(initial=0) > 1:
        # 0/255 images from OpenCV: threshold at half scale.
        water = m >= 128
    else:
        water = m >= PIXEL_WATER_THRESHOLD
    # Water pixels per patch as two small matrix products with a 0/1 block matrix: exact
    # (small integers in float32) and ~4x faster than a reshape-sum, which matters in a
    # simulator step budgeted at 0.5 ms.
    blocks = np.repeat(np.eye(GRID, dtype=np.float32), PATCH, axis=1)  # (16, 128)
    counts = blocks @ water.astype(np.float32) @ blocks.T  # (16, 16)
    return counts > PATCH * PATCH * PATCH_WATER_FRACTION
