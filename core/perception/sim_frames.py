"""Simulator frames with their ground truth, to measure a segmenter against (IoU, time)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from core.sim import RiverEnv

# Seeds split once: segmenter parameters are chosen on TUNING_RIVER_SEEDS only and
# reported on REPORT_RIVER_SEEDS (the project's rule for anything chosen).
TUNING_RIVER_SEEDS: tuple[int, ...] = (1000, 1001, 1002, 1003)
REPORT_RIVER_SEEDS: tuple[int, ...] = (0, 1, 2, 3, 4, 5)


@dataclass(frozen=True)
class TruthFrame:
    """A 640x480 RGB frame and the (128, 128) truth mask of the same view."""

    rgb: np.ndarray
    truth: np.ndarray
    preset: str
    river_seed: int


def sim_frames(
    river_seeds: Sequence[int],
    *,
    presets: Sequence[str] = ("easy", "medium", "hard"),
    per_river: int = 8,
    size: tuple[int, int] = (640, 480),
    seed: int = 0,
) -> Iterator[TruthFrame]:
    """``per_river`` frames per (preset, river) from random starts and a few random steps."""
    rng = np.random.default_rng(seed)
    for preset in presets:
        for river_seed in river_seeds:
            env = RiverEnv(preset=preset, river_seed=int(river_seed), display_size=size)
            for _ in range(per_river):
                env.reset(seed=int(rng.integers(0, 2**31 - 1)))
                for _ in range(int(rng.integers(0, 12))):
                    _, _, terminated, truncated, _ = env.step(tuple(rng.integers(0, 3, size=4)))
                    if terminated or truncated:
                        env.reset(seed=int(rng.integers(0, 2**31 - 1)))
                yield TruthFrame(env.render_rgb(size), env.render_mask(), preset, int(river_seed))
