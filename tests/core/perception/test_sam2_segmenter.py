"""The optional SAM2 adapter: refused with the reason when absent, prompts from OpenCV."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from core.perception.sam2_segmenter import (
    Sam2UnavailableError,
    Sam2WaterSegmenter,
    prompt_points,
    sam2_unavailable_reason,
)

HAVE_SAM2 = importlib.util.find_spec("sam2") is not None


@pytest.mark.skipif(HAVE_SAM2, reason="sam2 is installed here")
def test_without_the_package_it_says_how_to_get_it():
    with pytest.raises(Sam2UnavailableError, match=r"pip install 'spar-console\[sam2\]'"):
        Sam2WaterSegmenter("/nonexistent/sam2.pt")


@pytest.mark.skipif(not HAVE_SAM2, reason="sam2 is not installed (optional extra)")
def test_without_the_checkpoint_it_names_the_file(tmp_path):
    missing = tmp_path / "sam2.1_hiera_tiny.pt"
    assert sam2_unavailable_reason(missing) == f"SAM2 checkpoint not found: {missing}"
    with pytest.raises(Sam2UnavailableError, match="checkpoint not found"):
        Sam2WaterSegmenter(missing)


def test_prompts_lie_inside_water_and_inside_land():
    coarse = np.zeros((128, 128), bool)
    coarse[60:128, 40:90] = True  # the river in the lower middle
    coarse[5:8, 5:8] = True  # a speck that must not get a prompt
    points, labels = prompt_points(coarse, 640, 480, 3)
    assert sorted(labels.tolist()) == [0, 0, 0, 1, 1, 1]
    for (x, y), label in zip(points, labels, strict=True):
        col, row = int(x / 5), int(y / 3.75)
        assert coarse[row, col] == bool(label)
        if label:
            assert row >= 60 and 40 <= col < 90  # in the largest region, not the speck


def test_no_water_gives_only_negative_prompts():
    points, labels = prompt_points(np.zeros((128, 128), bool), 640, 480, 2)
    assert labels.tolist() == [0, 0] and points.shape == (2, 2)
