"""Camera frames for a real vehicle: a freshest-frame reader around OpenCV's VideoCapture.

Capture backends buffer frames; a loop that reads at its own pace would segment a frame
seconds old. A background thread here grabs continuously and keeps only the newest
frame, so ``read`` always returns what the camera sees now (or waits for the next one).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import cv2
import numpy as np

from core.runner.types import Frame


class VideoSourceError(RuntimeError):
    """The stream or device could not be opened or stopped delivering frames."""


class Capture(Protocol):
    """What the reader asks of ``cv2.VideoCapture`` (a test passes a fake camera)."""

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        """The source is open."""
        ...

    def read(self) -> tuple[bool, np.ndarray]:
        """(False, ...) when no frame came, else (True, the BGR frame)."""
        ...

    def release(self) -> None:
        """Close the source."""
        ...


class FreshestFrameReader:
    """A ``FrameSource`` over ``cv2.VideoCapture(source)`` (RTSP/UDP/HTTP URL, file or device).

    ``read`` returns a frame newer than the previous ``read`` (never the same twice),
    waiting up to ``stale_after_s`` for it. ``telemetry`` (optional) is attached to each
    frame, e.g. the vehicle's latest snapshot.
    """

    def __init__(
        self,
        source: str | int,
        *,
        open_timeout_s: float = 10.0,
        stale_after_s: float = 2.0,
        telemetry: Callable[[], dict[str, Any]] | None = None,
        capture: Capture | None = None,
    ) -> None:
        self.source = source
        self.stale_after_s = stale_after_s
        self._telemetry = telemetry
        self._cap = capture if capture is not None else _open_capture(source, open_timeout_s)
        if not self._cap.isOpened():
            raise VideoSourceError(f"cannot open video source {source!r}")
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._seq = 0  # frames grabbed so far
        self._read_seq = 0  # last sequence handed out
        self.dropped = 0  # frames overwritten before anyone read them
        self._stop = threading.Event()
        self._error: str | None = None
        self._thread = threading.Thread(target=self._grab, name="freshest-frame", daemon=True)
        self._thread.start()

    def _grab(self) -> None:
        while not self._stop.is_set():
            ok, bgr = self._cap.read()
            if not ok:
                with self._cond:
                    self._error = f"video source {self.source!r} stopped delivering frames"
                    self._cond.notify_all()
                return
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            with self._cond:
                if self._seq > self._read_seq:
                    self.dropped += 1
                self._frame, self._seq = rgb, self._seq + 1
                self._cond.notify_all()

    def read(self) -> Frame:
        """The newest frame not yet read (waits up to ``stale_after_s`` for one)."""
        deadline = time.monotonic() + self.stale_after_s
        with self._cond:
            while self._seq <= self._read_seq:
                if self._error is not None:
                    raise VideoSourceError(self._error)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise VideoSourceError(
                        f"no new frame from {self.source!r} for {self.stale_after_s:g} s"
                    )
                self._cond.wait(left)
            assert self._frame is not None
            frame, self._read_seq = self._frame, self._seq
        telemetry = self._telemetry() if self._telemetry is not None else None
        return Frame(t=self._read_seq, rgb=frame, telemetry=telemetry)

    @property
    def frames_grabbed(self) -> int:
        """Frames read from the source so far."""
        return self._seq

    def close(self) -> None:
        """Stop the grabbing thread and release the capture."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._cap.release()

    def __enter__(self) -> FreshestFrameReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_capture(source: str | int, timeout_s: float) -> Capture:
    params = [
        cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
        int(timeout_s * 1000),
        cv2.CAP_PROP_READ_TIMEOUT_MSEC,
        int(timeout_s * 1000),
    ]
    if isinstance(source, int):
        return cv2.VideoCapture(source, cv2.CAP_ANY, params)
    return cv2.VideoCapture(str(source), cv2.CAP_ANY, params)
