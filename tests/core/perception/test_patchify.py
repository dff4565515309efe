"""The paper's patch rule: a patch is water when strictly more than half its pixels are."""

from __future__ import annotations

import numpy as np
import pytest

from core.perception import patchify_mask


def _mask_with_water_pixels(n: int, value: float = 1.0) -> np.ndarray:
    mask = np.zeros((128, 128), dtype=np.float32)
    patch = np.zeros(64, dtype=np.float32)
    patch[:n] = value
    mask[8:16, 16:24] = patch.reshape(8, 8)  # grid cell (1, 2)
    return mask


def test_exactly_half_the_pixels_is_not_water_one_more_is() -> None:
    assert not patchify_mask(_mask_with_water_pixels(32))[1, 2]
    grid = patchify_mask(_mask_with_water_pixels(33))
    assert grid[1, 2]
    assert grid.sum() == 1


def test_pixel_threshold_is_half_inclusive() -> None:
    assert patchify_mask(_mask_with_water_pixels(64, 0.5))[1, 2]
    assert not patchify_mask(_mask_with_water_pixels(64, 0.4999))[1, 2]


def test_grid_is_row_major_16_by_16() -> None:
    mask = np.zeros((128, 128), dtype=bool)
    mask[120:, :8] = True  # bottom-left patch
    grid = patchify_mask(mask)
    assert grid.shape == (16, 16)
    assert grid[15, 0] and grid.sum() == 1
    assert grid.reshape(-1)[15 * 16] == 1


@pytest.mark.parametrize("shape", [(64, 64), (128, 127), (128, 128, 3)])
def test_wrong_shape_is_a_clear_error(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="128x128"):
        patchify_mask(np.zeros(shape))


def test_matches_a_direct_count_on_random_masks() -> None:
    rng = np.random.default_rng(0)
    for density in (0.3, 0.5, 0.51, 0.7):
        mask = rng.random((128, 128)) < density
        direct = mask.reshape(16, 8, 16, 8).sum(axis=(1, 3)) > 32
        np.testing.assert_array_equal(patchify_mask(mask), direct)
        np.testing.assert_array_equal(patchify_mask(mask.astype(np.float32)), direct)
        np.testing.assert_array_equal(patchify_mask(mask.astype(np.uint8) * 255), direct)
    assert patchify_mask(np.zeros((128, 128), bool)).dtype == np.bool_
