"""The OpenCV water segmenter: colour and texture cues on a 128x128 copy of the frame.

Water seen from a drone is a band of blue-green hue, saturated but neither dark nor
bright (the sky shares the hue but is brighter; haze is unsaturated), and it is smooth
next to grass and banks. Working at the mask's own resolution keeps a 640x480 frame
well under a millisecond: resize (bilinear), HSV thresholds, a local-contrast test, and a
morphological close that fills specular glints. Every threshold is a field of
``WaterSegmenterParams``, tunable from the admin page and stored with the sortie.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from core.perception.patchify import MASK_SIZE
from core.runner.types import Frame


class SegmenterParamsError(ValueError):
    """A segmenter parameter out of range."""


@dataclass(frozen=True)
class WaterSegmenterParams:
    """Thresholds in OpenCV's 8-bit HSV (hue 0-179, saturation and value 0-255)."""

    hue_min: int = 86
    hue_max: int = 106
    saturation_min: int = 60
    value_min: int = 30
    value_max: int = 200
    # Local contrast (std of V over a window) above this is texture, not water; 255 = off.
    texture_max: float = 40.0
    texture_window: int = 5
    close_size: int = 3  # morphological close kernel (fills glints); 0 = off
    open_size: int = 0  # morphological open kernel (removes specks); 0 = off

    def __post_init__(self) -> None:
        for name in _INT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SegmenterParamsError(f"{name} must be an integer, got {value!r}")
        _bounded("hue_min", self.hue_min, 0, 179)
        _bounded("hue_max", self.hue_max, self.hue_min, 179)
        _bounded("saturation_min", self.saturation_min, 0, 255)
        _bounded("value_min", self.value_min, 0, 255)
        _bounded("value_max", self.value_max, self.value_min, 255)
        _bounded("texture_max", self.texture_max, 0, 255)
        for name in ("texture_window", "close_size", "open_size"):
            _bounded(name, getattr(self, name), 0, 31)
        if self.texture_window % 2 == 0 and self.texture_window:
            raise SegmenterParamsError(f"texture_window must be odd, got {self.texture_window}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, to store with a sortie."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> WaterSegmenterParams:
        """Parameters from stored or submitted values (unknown keys refused)."""
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise SegmenterParamsError(f"unknown segmenter parameter(s): {', '.join(unknown)}")
        return cls(**values)


_INT_FIELDS = (
    "hue_min",
    "hue_max",
    "saturation_min",
    "value_min",
    "value_max",
    "texture_window",
    "close_size",
    "open_size",
)


class OpenCvWaterSegmenter:
    """A ``core.runner`` ``Segmenter`` for real (or simulated) RGB video."""

    name = "opencv-water"

    def __init__(self, params: WaterSegmenterParams | None = None) -> None:
        self.params = params or WaterSegmenterParams()
        p = self.params
        self._lo = np.array([p.hue_min, p.saturation_min, p.value_min], dtype=np.uint8)
        self._hi = np.array([p.hue_max, 255, p.value_max], dtype=np.uint8)
        self._close = _kernel(p.close_size)
        self._open = _kernel(p.open_size)

    def segment(self, frame: Frame) -> np.ndarray:
        """(128, 128) bool water mask of the frame's RGB image."""
        return self.segment_rgb(frame.rgb())

    def segment_rgb(self, rgb: np.ndarray) -> np.ndarray:
        """(128, 128) bool water mask of an (H, W, 3) uint8 RGB image."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        p = self.params
        # Bilinear, not area: 5x cheaper on 640x480 (0.17 vs 0.85 ms) and as accurate on
        # the tuning frames (IoU 0.984 vs 0.981); the close below does the smoothing.
        small = cv2.resize(rgb, (MASK_SIZE, MASK_SIZE), interpolation=cv2.INTER_LINEAR)
        hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV)
        mask = cv2.inRange(hsv, self._lo, self._hi)  # 0/255
        if p.texture_max < 255 and p.texture_window > 1:
            v = hsv[:, :, 2].astype(np.float32)
            k = (p.texture_window, p.texture_window)
            mean = cv2.blur(v, k)
            var = cv2.blur(v * v, k) - mean * mean
            smooth = (var <= p.texture_max * p.texture_max).astype(np.uint8) * 255
            mask = cv2.bitwise_and(mask, smooth)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        return mask > 0


def _kernel(size: int) -> np.ndarray | None:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if size > 1 else None


def _bounded(name: str, value: object, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SegmenterParamsError(f"{name} must be a number, got {value!r}")
    # An int is finite however long (np.isfinite raised TypeError past 64 bits).
    if isinstance(value, float) and not math.isfinite(value):
        raise SegmenterParamsError(f"{name} must be a number, got {value!r}")
    if not lo <= value <= hi:
        raise SegmenterParamsError(f"{name} must be within [{lo:g}, {hi:g}], got {value}")


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two water masks (1.0 when both are empty)."""
    a, b = np.asarray(pred) >= 0.5, np.asarray(truth) >= 0.5
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b) / union)
