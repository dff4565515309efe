"""Corrupt the water mask the way real segmentation fails, with one severity knob.

Four failure modes seen in the field: specular glare (sun on water reads as not-water),
bridge shadows (the dark band under a deck is missed), bank confusion (wet banks taken
for water, or the water edge eaten away) and random patch flips. All draws come from the
generator passed in, so a seeded episode is corrupted identically every time.
"""

from __future__ import annotations

import cv2
import numpy as np

from core.perception.patchify import PATCH, patchify_mask

GLARE_PROBABILITY = 0.6
BANK_CONFUSION_PROBABILITY = 0.5
PATCH_FLIP_PROBABILITY = 0.04
SHADOW_DEPTH_FRACTION = 0.12  # of the image height, at full severity


def add_glare(mask: np.ndarray, ellipses: np.ndarray) -> np.ndarray:
    """Blind out (set to not-water) the filled ellipses (n, 5): cx, cy, rx, ry, angle_deg."""
    glare = np.zeros(mask.shape, dtype=np.uint8)
    for cx, cy, rx, ry, angle in ellipses.tolist():
        axes = (max(1, int(rx)), max(1, int(ry)))
        cv2.ellipse(glare, (int(cx), int(cy)), axes, float(angle), 0.0, 360.0, 1, thickness=-1)
    out = mask.copy()
    out[glare.astype(bool)] = 0.0
    return out


def add_bridge_shadow(mask: np.ndarray, deck: np.ndarray, depth_px: int) -> np.ndarray:
    """Mark the ``depth_px`` image rows under every deck pixel as not-water."""
    out = mask.copy()
    if depth_px <= 0 or not deck.any():
        return out
    # A column kernel anchored at its bottom smears every deck pixel downwards.
    kernel = np.ones((depth_px + 1, 1), dtype=np.uint8)
    shadow = cv2.dilate(deck.astype(np.uint8), kernel, anchor=(0, depth_px))
    out[shadow.astype(bool)] = 0.0
    return out


def confuse_banks(mask: np.ndarray, radius_px: int, widen: bool) -> np.ndarray:
    """Grow the water over its banks (``widen``) or eat its edges away by ``radius_px``."""
    k = 2 * max(1, radius_px) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    out = cv2.dilate(mask, kernel) if widen else cv2.erode(mask, kernel)
    return np.asarray(out, dtype=np.float32)


def flip_patches(mask: np.ndarray, flips: np.ndarray) -> np.ndarray:
    """Invert the patch-level verdict of the (16, 16) ``flips`` patches."""
    out = mask.copy()
    cells = np.argwhere(flips).tolist()
    if not cells:
        return out
    water = patchify_mask(out)
    for r, c in cells:
        out[r * PATCH : (r + 1) * PATCH, c * PATCH : (c + 1) * PATCH] = 0.0 if water[r, c] else 1.0
    return out


def corrupt_mask(
    mask: np.ndarray, deck: np.ndarray, rng: np.random.Generator, severity: float
) -> np.ndarray:
    """A corrupted float32 copy of ``mask`` (H, W, 0/1 values); ``deck`` marks bridge pixels."""
    if not 0.0 <= severity <= 1.0:
        raise ValueError(f"noise severity must be within [0, 1], got {severity}")
    out = mask.astype(np.float32, copy=True)
    if severity == 0.0:
        return out
    h, w = out.shape
    # Every draw happens whatever the frame shows, so the random stream (and thus the
    # corruption of later frames) does not depend on the scene.
    glare_on = rng.random() < GLARE_PROBABILITY * severity
    n_glare = int(rng.integers(1, 4))
    ellipses = np.column_stack(
        [
            rng.uniform([0.0, h / 3], [w, h], size=(3, 2)),
            rng.uniform(0.03, 0.08 + 0.12 * severity, size=(3, 2)) * np.array([w, 0.5 * w]),
            rng.uniform(0.0, 180.0, size=3),
        ]
    )
    bank_on = rng.random() < BANK_CONFUSION_PROBABILITY * severity
    widen = bool(rng.random() < 0.5)
    flips = rng.random((h // PATCH, w // PATCH)) < PATCH_FLIP_PROBABILITY * severity

    if glare_on:
        out = add_glare(out, ellipses[:n_glare])
    out = add_bridge_shadow(out, deck, round(SHADOW_DEPTH_FRACTION * severity * h))
    if bank_on:
        out = confuse_banks(out, max(1, round(3 * severity)), widen)
    if flips.any():
        out = flip_patches(out, flips)
    return out
