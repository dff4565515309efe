"""The OpenCV water segmenter against the simulator's truth, and its parameters."""

from __future__ import annotations

import numpy as np
import pytest

from core.perception.sim_frames import REPORT_RIVER_SEEDS, TUNING_RIVER_SEEDS, sim_frames
from core.perception.water_segmenter import (
    OpenCvWaterSegmenter,
    SegmenterParamsError,
    WaterSegmenterParams,
    mask_iou,
)
from core.runner import Frame


def test_it_finds_the_simulators_water_on_frames_it_was_not_tuned_on():
    assert not set(TUNING_RIVER_SEEDS) & set(REPORT_RIVER_SEEDS)
    seg = OpenCvWaterSegmenter()
    frames = list(sim_frames(REPORT_RIVER_SEEDS[:2], per_river=2, seed=5))
    ious = [mask_iou(seg.segment_rgb(f.rgb), f.truth) for f in frames]
    assert np.mean(ious) >= 0.9, ious


def test_it_is_a_runner_segmenter_on_frames():
    f = next(sim_frames([0], presets=["easy"], per_river=1))
    mask = OpenCvWaterSegmenter().segment(Frame(t=0, rgb=f.rgb))
    assert mask.shape == (128, 128) and mask.dtype == np.bool_


def test_a_frame_without_water_gives_an_empty_mask():
    grass = np.zeros((480, 640, 3), np.uint8)
    grass[:] = (78, 116, 54)
    assert not OpenCvWaterSegmenter().segment_rgb(grass).any()


def test_a_textured_blue_surface_is_not_water_when_the_texture_cue_is_on():
    rng = np.random.default_rng(0)
    noisy = np.clip(rng.normal((36, 78, 108), 60, size=(480, 640, 3)), 0, 255).astype(np.uint8)
    textured = OpenCvWaterSegmenter(WaterSegmenterParams(close_size=0)).segment_rgb(noisy)
    colour_only = OpenCvWaterSegmenter(WaterSegmenterParams(texture_max=255, close_size=0))
    assert textured.mean() < colour_only.segment_rgb(noisy).mean()


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"hue_min": -1}, "hue_min"),
        ({"hue_min": 100, "hue_max": 90}, "hue_max"),
        ({"texture_window": 4}, "odd"),
        ({"value_max": float("nan")}, "value_max"),
        ({"colour": 3}, "unknown segmenter parameter"),
        ({"close_size": 3.5}, "integer"),
    ],
)
def test_bad_parameters_are_refused(values, message):
    with pytest.raises(SegmenterParamsError, match=message):
        WaterSegmenterParams.from_dict(values)


def test_parameters_round_trip_through_a_dict():
    p = WaterSegmenterParams(hue_min=80, close_size=0)
    assert WaterSegmenterParams.from_dict(p.as_dict()) == p


def test_bad_images_are_refused():
    with pytest.raises(ValueError, match="uint8 RGB"):
        OpenCvWaterSegmenter().segment_rgb(np.zeros((10, 10), np.uint8))


def test_iou():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    assert mask_iou(a, b) == 1.0
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
