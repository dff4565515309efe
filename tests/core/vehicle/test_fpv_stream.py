"""The simulator's FPV over HTTP (MJPEG), and the real-vehicle path that reads it:
MAVSDK over MAVLink + a video stream + the OpenCV segmenter, through the step loop."""

from __future__ import annotations

import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from core.model.novice import load_novice
from core.perception.water_segmenter import OpenCvWaterSegmenter, mask_iou
from core.runner import Decision, DecisionOrigin, PolicySlot, Stepped
from core.runner.rigs import link_rig
from core.vehicle import FreshestFrameReader, MavlinkVehicleSim, open_vehicle
from core.vehicle.fpv_stream import FpvStreamServer
from tests.core.vehicle.conftest import CONFIG, FAST, next_port

pytestmark = pytest.mark.timeout(60)


class Approve:
    def decide(self, request):
        return Decision(origin=DecisionOrigin.HUMAN, decided_by=1)


def test_the_stream_shows_the_simulators_view_at_its_pose():
    sim = MavlinkVehicleSim(f"udpout:127.0.0.1:{next_port()}", FAST)  # not started: no link
    with_pose = sim.frame().rgb()
    stream = FpvStreamServer(lambda: sim.frame().rgb(), port=next_port(), fps=30).start()
    try:
        jpeg = urllib.request.urlopen(stream.url.replace("mjpg", "jpg"), timeout=5).read()
        decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert decoded is not None
        still = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
        with FreshestFrameReader(stream.url, open_timeout_s=5.0) as reader:
            frame = reader.read().rgb()
        for image in (still, frame):
            assert image.shape == with_pose.shape
            assert np.abs(image.astype(int) - with_pose).mean() < 4.0  # JPEG noise only
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(stream.url.replace("fpv.mjpg", "nothing"), timeout=5)
    finally:
        stream.stop()


def test_a_real_vehicle_flies_on_its_video_stream_with_the_opencv_segmenter():
    port, video_port = next_port(), next_port()
    sim = MavlinkVehicleSim(f"udpout:127.0.0.1:{port}", FAST).start()
    stream = FpvStreamServer(lambda: sim.frame().rgb(), port=video_port, fps=30).start()
    try:
        with open_vehicle(f"udpin://127.0.0.1:{port}", CONFIG, video=stream.url) as link:
            vehicle = link.vehicle
            vehicle.arm_and_takeoff(6.0)
            segmenter = OpenCvWaterSegmenter()
            rig = link_rig(link, Approve(), segmenter)
            loop = rig.loop(PolicySlot(load_novice().net, checkpoint_id=1))
            first = loop.start()
            assert first.truth_mask is None and first.telemetry["gps_fix"] == "3d"
            results = [loop.step() for _ in range(5)]
            assert all(isinstance(r, Stepped) and r.execution.info["reached"] for r in results)
            # The streamed frame is the simulator's view: its water is found.
            frame = link.frames.read()
            truth = sim.frame().truth_mask
            assert truth is not None
            iou = mask_iou(segmenter.segment(frame), truth)
            assert iou > 0.8, iou
            vehicle.land()
            assert vehicle.wait_landed(10.0)
    finally:
        stream.stop()
        sim.stop()
