"""An optional SAM2 water segmenter: a local SAM2 checkpoint prompted by the OpenCV mask.

SAM2 segments objects, not "water"; it is prompted with points the OpenCV segmenter is
sure about (inside its largest water region: positive; far from any water: negative),
and its mask is squeezed to 128x128. The package (``pip install 'spar-console[sam2]'``)
and a checkpoint file are both optional; without either, construction raises
``Sam2UnavailableError`` saying which is missing, and callers skip this segmenter.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core.perception.patchify import MASK_SIZE
from core.perception.water_segmenter import OpenCvWaterSegmenter
from core.runner.types import Frame


class Sam2UnavailableError(RuntimeError):
    """SAM2 cannot run here: the package or the checkpoint is missing."""


def sam2_unavailable_reason(checkpoint: str | Path | None) -> str | None:
    """Why SAM2 cannot be loaded with ``checkpoint`` (None when it can be tried)."""
    if importlib.util.find_spec("sam2") is None:
        return "the sam2 package is not installed (pip install 'spar-console[sam2]')"
    if checkpoint is None:
        return "no SAM2 checkpoint given (a local .pt file, e.g. sam2.1_hiera_tiny.pt)"
    if not Path(checkpoint).is_file():
        return f"SAM2 checkpoint not found: {checkpoint}"
    return None


class Sam2WaterSegmenter:
    """A ``core.runner`` ``Segmenter`` backed by SAM2's image predictor (CPU by default)."""

    name = "sam2"

    def __init__(
        self,
        checkpoint: str | Path | None,
        *,
        model_cfg: str = "configs/sam2.1/sam2.1_hiera_t.yaml",
        device: str = "cpu",
        prompter: OpenCvWaterSegmenter | None = None,
        n_points: int = 4,
    ) -> None:
        reason = sam2_unavailable_reason(checkpoint)
        if reason is not None:
            raise Sam2UnavailableError(reason)
        from sam2.build_sam import build_sam2
        from sam2.sam2_image_predictor import SAM2ImagePredictor

        self.checkpoint = Path(str(checkpoint))
        self.prompter = prompter or OpenCvWaterSegmenter()
        self.n_points = n_points
        self._predictor: Any = SAM2ImagePredictor(
            build_sam2(model_cfg, str(self.checkpoint), device=device)
        )

    def segment(self, frame: Frame) -> np.ndarray:
        """(128, 128) bool water mask."""
        rgb = frame.rgb()
        coarse = self.prompter.segment_rgb(rgb)
        points, labels = prompt_points(coarse, rgb.shape[1], rgb.shape[0], self.n_points)
        if len(points) == 0 or labels.max(initial=0) == 0:
            return coarse  # no water to prompt with: nothing for SAM2 to find either
        self._predictor.set_image(rgb)
        masks, _, _ = self._predictor.predict(
            point_coords=points, point_labels=labels, multimask_output=False
        )
        full = np.asarray(masks[0], dtype=np.uint8)
        small = cv2.resize(full, (MASK_SIZE, MASK_SIZE), interpolation=cv2.INTER_NEAREST)
        return small > 0


def prompt_points(
    coarse: np.ndarray, width: int, height: int, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` positive points deep inside the largest water region of ``coarse`` and
    ``n`` negative points deep inside land, in (x, y) pixels of a ``width`` x ``height`` image."""
    water = coarse.astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(water, connectivity=4)
    pts: list[tuple[float, float]] = []
    lab: list[int] = []
    sx, sy = width / coarse.shape[1], height / coarse.shape[0]
    if count > 1:
        largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        region = (labels == largest).astype(np.uint8)
        pts_w = _deepest(region, n)
        pts += [((x + 0.5) * sx, (y + 0.5) * sy) for x, y in pts_w]
        lab += [1] * len(pts_w)
    pts_l = _deepest((water == 0).astype(np.uint8), n)
    pts += [((x + 0.5) * sx, (y + 0.5) * sy) for x, y in pts_l]
    lab += [0] * len(pts_l)
    return np.asarray(pts, dtype=np.float32).reshape(-1, 2), np.asarray(lab, dtype=np.int32)


def _deepest(region: np.ndarray, n: int) -> list[tuple[int, int]]:
    """``n`` pixels of ``region`` farthest from its border, spread out (greedy)."""
    region = region.copy()
    # The image edge is a border too (and a region without one has no finite distance).
    region[[0, -1], :] = 0
    region[:, [0, -1]] = 0
    if not region.any():
        return []
    dist = cv2.distanceTransform(region, cv2.DIST_L2, 3)
    picked: list[tuple[int, int]] = []
    for _ in range(n):
        y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
        if dist[y, x] <= 0:
            break
        picked.append((int(x), int(y)))
        cv2.circle(dist, (int(x), int(y)), max(4, int(dist[y, x])), 0, -1)
    return picked
