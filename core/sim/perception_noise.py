"""Corrupt the water mask the way real segmentation fails, with one severity knob.

Four failure modes seen in the field: specular glare (sun on water reads as not-water),
bridge shadows (the dark band under a deck is missed), bank confusion (wet banks taken
for water, or the water edge eaten away) and random patch flips. All draws come from the
generator passed in, so a seeded episode is corrupted identically every time.
"""

from __future__ import annotations

import cv2
import numpy as np

from core.perception.patchify import PATCH

GLARE_PROBABILITY = 0.6
BANK_CONFUSION_PROBABILITY = 0.5
PATCH_FLIP_PROBABILITY = 0.04
SHADOW_DEPTH_FRACTION = 0.12  # of the image height, at full severity


def corrupt_mask(
    mask: np.ndarray, deck: np.ndarray, rng: np.random.Generator, severity: float
) -> np.ndarray:
    """A corrupted copy of ``mask`` (H, W float32 0/1); ``deck`` marks bridge pixels."""
    if not 0.0 <= severity <= 1.0:
        raise ValueError(f"noise severity must be within [0, 1], got {severity}")
    out = mask.copy()
    if severity == 0.0:
        return out
    h, w = out.shape
    # Every draw happens whatever the frame shows, so the random stream (and thus the
    # corruption of later frames) does not depend on the scene.
    glare_on = rng.random() < GLARE_PROBABILITY * severity
    n_glare = int(rng.integers(1, 4))
    centers = rng.uniform([0.0, h / 3], [w, h], size=(3, 2))
    radii = rng.uniform(0.03, 0.08 + 0.12 * severity, size=(3, 2)) * w
    angles = rng.uniform(0.0, 180.0, size=3)
    bank_on = rng.random() < BANK_CONFUSION_PROBABILITY * severity
    dilate = rng.random() < 0.5
    flips = rng.random((h // PATCH, w // PATCH)) < PATCH_FLIP_PROBABILITY * severity

    if glare_on:
        glare = np.zeros((h, w), dtype=np.uint8)
        for i in range(n_glare):
            cv2.ellipse(
                glare,
                (int(centers[i, 0]), int(centers[i, 1])),
                (max(1, int(radii[i, 0])), max(1, int(radii[i, 1] * 0.5))),
                float(angles[i]),
                0.0,
                360.0,
                1,
                thickness=-1,
            )
        out[glare.astype(bool)] = 0.0

    depth = round(SHADOW_DEPTH_FRACTION * severity * h)
    if depth > 0 and deck.any():
        shadow = np.zeros_like(deck)
        for i in range(1, depth + 1):
            shadow[i:] |= deck[:-i]
        out[shadow] = 0.0

    if bank_on:
        k = 1 + 2 * max(1, round(3 * severity))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        out = (cv2.dilate(out, kernel) if dilate else cv2.erode(out, kernel)).astype(np.float32)

    if flips.any():
        grid = out.reshape(h // PATCH, PATCH, w // PATCH, PATCH)
        water_patch = grid.mean(axis=(1, 3)) > 0.5
        flipped = np.where(water_patch, 0.0, 1.0).astype(np.float32)
        fill = np.repeat(np.repeat(flipped, PATCH, axis=0), PATCH, axis=1)
        big = np.repeat(np.repeat(flips, PATCH, axis=0), PATCH, axis=1)
        out = np.where(big, fill, out).astype(np.float32)
    return out
