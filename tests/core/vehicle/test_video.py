"""The freshest-frame reader: never a stale buffered frame, never the same frame twice."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from core.vehicle import FreshestFrameReader, VideoSourceError
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(30)


class CountingCamera:
    """A capture that delivers numbered frames at ``fps`` (the number in pixel [0, 0])."""

    def __init__(self, fps: float = 200.0, frames: int | None = None) -> None:
        self.period = 1.0 / fps
        self.frames = frames
        self.n = 0
        self.calls = 0  # reads asked for, the one that found no frame included
        self.released = threading.Event()

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return True

    def read(self):
        self.calls += 1
        if self.released.is_set() or (self.frames is not None and self.n >= self.frames):
            return False, None
        time.sleep(self.period)
        self.n += 1
        img = np.zeros((4, 4, 3), np.uint8)
        img[0, 0, 0] = self.n % 256  # BGR blue channel -> RGB channel 2
        img[0, 0, 1] = self.n // 256
        return True, img

    def release(self) -> None:
        self.released.set()


def number(frame) -> int:
    rgb = frame.rgb()
    return int(rgb[0, 0, 2]) + 256 * int(rgb[0, 0, 1])


def test_a_slow_reader_gets_the_newest_frame_not_the_next_buffered_one():
    cam = CountingCamera(fps=200.0)
    with FreshestFrameReader("counting", capture=cam) as reader:
        first = number(reader.read())
        wait_for(lambda: cam.n - first >= 10, 10.0, "ten more frames from the camera")
        arrived = cam.n - first
        second = number(reader.read())
        newest = cam.n
        # The newest frame, not the one after ``first``: everything between was skipped.
        assert arrived >= 3 and second - first >= arrived - 1 and newest - second <= 3
        assert reader.dropped >= second - first - 1
        # Never the same frame twice: the next read waits for a new one.
        assert number(reader.read()) > second
    assert cam.released.is_set()


def test_a_stalled_source_raises_instead_of_repeating_a_frame():
    cam = CountingCamera(fps=200.0, frames=3)
    with FreshestFrameReader("three frames", capture=cam, stale_after_s=0.5) as reader:
        # The reader asked for a fourth frame: the third is the newest it will ever have.
        wait_for(lambda: cam.calls > 3, 10.0, "the reader to find the source dry")
        assert number(reader.read()) == 3
        with pytest.raises(VideoSourceError, match="stopped delivering frames"):
            reader.read()


def test_it_reads_a_real_video_file_through_opencv(tmp_path):
    path = tmp_path / "fpv.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (64, 48))
    for i in range(10):
        writer.write(np.full((48, 64, 3), (i * 20, 100, 50), np.uint8))
    writer.release()
    with FreshestFrameReader(str(path), telemetry=lambda: {"armed": True}) as reader:
        frame = reader.read()
        assert frame.rgb().shape == (48, 64, 3) and frame.telemetry == {"armed": True}
        assert frame.truth_mask is None


def test_an_unopenable_source_is_refused():
    with pytest.raises(VideoSourceError, match="cannot open video source"):
        FreshestFrameReader("/nonexistent/stream.mp4", open_timeout_s=1.0)
