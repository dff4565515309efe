"""Segmenters that need nothing outside core: the simulator's ground truth."""

from __future__ import annotations

import numpy as np

from core.runner.types import Frame


class GroundTruthSegmenter:
    """The simulated camera's own mask (with the simulator's perception noise, if on)."""

    name = "ground-truth"

    def segment(self, frame: Frame) -> np.ndarray:
        """The frame's truth mask; refuses frames of a real camera."""
        if frame.truth_mask is None:
            raise ValueError(
                "ground-truth segmentation needs a simulated camera; real video needs a"
                " segmenter such as the OpenCV one"
            )
        return frame.truth_mask
