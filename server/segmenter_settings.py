"""The OpenCV water segmenter's parameters as the admin tuned them, kept in the data dir.

``SPAR_SEGMENTER_PARAMS`` (JSON) gives the starting values; once an admin changes them
(``PUT /api/segmenter``) they are written to ``<data dir>/segmenter.json`` and win over
the environment from then on, across restarts. A sortie takes the values current when
it is created and stores them with its config, so a later change never rewrites what a
flown sortie ran with.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path
from typing import Any, Literal

from core.perception.water_segmenter import SegmenterParamsError, WaterSegmenterParams

log = logging.getLogger(__name__)

FILE_NAME = "segmenter.json"


class SegmenterSettings:
    """The current ``WaterSegmenterParams``; thread-safe, persisted on every change."""

    def __init__(self, data_dir: Path, initial: dict[str, Any] | None = None) -> None:
        self.path = data_dir / FILE_NAME
        self._lock = threading.Lock()
        # Bad environment values stop the server at start (a clear error), as before.
        self.environment = WaterSegmenterParams.from_dict(dict(initial or {}))
        self._params = self._load() or self.environment

    @property
    def source(self) -> Literal["admin", "environment"]:
        """Where the current values come from: ``"admin"`` (the file) or ``"environment"``."""
        return "admin" if self.path.exists() else "environment"

    def get(self) -> WaterSegmenterParams:
        """The values a sortie created now flies with."""
        return self._params

    def update(self, changes: dict[str, Any]) -> WaterSegmenterParams:
        """Apply ``changes`` (some fields) to the current values, validate, persist, return.

        Raises ``SegmenterParamsError`` with the reason; nothing changes then.
        """
        with self._lock:
            merged = {**self._params.as_dict(), **changes}
            params = WaterSegmenterParams.from_dict(merged)
            self._write(params)
            self._params = params
            return params

    def reset(self) -> WaterSegmenterParams:
        """Back to the environment's values (the file is removed)."""
        with self._lock:
            self.path.unlink(missing_ok=True)
            self._params = self.environment
            return self._params

    def _load(self) -> WaterSegmenterParams | None:
        if not self.path.exists():
            return None
        try:
            data = json.loads(self.path.read_text())
            if not isinstance(data, dict):
                raise SegmenterParamsError("not a JSON object")
            return WaterSegmenterParams.from_dict(data)
        except (OSError, ValueError, TypeError) as exc:
            # A damaged file must not stop the server: say so, fly the environment's values.
            log.error("ignoring %s (%s); using SPAR_SEGMENTER_PARAMS", self.path, exc)
            return None

    def _write(self, params: WaterSegmenterParams) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".json.tmp")
        with open(tmp, "w") as f:
            json.dump(params.as_dict(), f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)  # atomic: a crash leaves the old or the new file


# What the admin form shows per field: bounds (as WaterSegmenterParams checks them; the
# hue and value maxima must also be at least their minima), integer or not, and meaning.
FIELDS: dict[str, dict[str, Any]] = {
    "hue_min": {"min": 0, "max": 179, "integer": True, "help": "lowest water hue (OpenCV 0-179)"},
    "hue_max": {"min": 0, "max": 179, "integer": True, "help": "highest water hue (>= hue_min)"},
    "saturation_min": {"min": 0, "max": 255, "integer": True, "help": "haze is less saturated"},
    "value_min": {"min": 0, "max": 255, "integer": True, "help": "darker is shadow, not water"},
    "value_max": {"min": 0, "max": 255, "integer": True, "help": "brighter is sky (>= value_min)"},
    "texture_max": {
        "min": 0,
        "max": 255,
        "integer": False,
        "help": "local contrast above this is bank or grass; 255 turns the test off",
    },
    "texture_window": {"min": 0, "max": 31, "integer": True, "help": "contrast window (odd)"},
    "close_size": {"min": 0, "max": 31, "integer": True, "help": "fills glints; 0 = off"},
    "open_size": {"min": 0, "max": 31, "integer": True, "help": "removes specks; 0 = off"},
}
