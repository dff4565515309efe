"""The one place where river seeds are split between training and evaluation.

Pretraining draws its procedural rivers from ``TRAIN_RIVER_SEEDS`` and every evaluation
(the novice's manifest, the benchmarks, the paper protocol) uses ``EVAL_RIVER_SEEDS``;
the two ranges must never overlap, or an evaluation would score a policy on rivers it
was trained on. ``check_train_seeds`` is the guard that training code calls.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final

EVAL_RIVER_SEEDS: Final = range(0, 1_000)
TRAIN_RIVER_SEEDS: Final = range(10_000, 1_000_000)

# The novice's manifest reports its metrics over 20 initial conditions: 5 on each of the
# first 4 evaluation rivers, so that the numbers average over rivers and over starts.
NOVICE_EVAL_RIVERS: Final = (0, 1, 2, 3)
NOVICE_EVAL_ICS_PER_RIVER: Final = 5


class SeedSplitError(ValueError):
    """A seed that falls on the wrong side of the train / evaluation split."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Which river (procedural seed) and which initial condition (reset seed) to fly."""

    river_seed: int
    ic_seed: int

    def __post_init__(self) -> None:
        for name in ("river_seed", "ic_seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise SeedSplitError(f"{name} must be a non-negative int, got {v!r}")


def check_split() -> None:
    """Raise ``SeedSplitError`` if the training and evaluation ranges overlap."""
    lo = max(TRAIN_RIVER_SEEDS.start, EVAL_RIVER_SEEDS.start)
    hi = min(TRAIN_RIVER_SEEDS.stop, EVAL_RIVER_SEEDS.stop)
    if lo < hi:
        raise SeedSplitError(f"training and evaluation river seeds overlap on [{lo}, {hi})")


def check_train_seeds(seeds: Iterable[int]) -> None:
    """Refuse any training river seed outside ``TRAIN_RIVER_SEEDS`` (so never an eval one)."""
    check_split()
    for s in seeds:
        if s in EVAL_RIVER_SEEDS:
            raise SeedSplitError(f"river seed {s} is an evaluation seed; it cannot be trained on")
        if s not in TRAIN_RIVER_SEEDS:
            raise SeedSplitError(
                f"river seed {s} is outside the training range "
                f"[{TRAIN_RIVER_SEEDS.start}, {TRAIN_RIVER_SEEDS.stop})"
            )


def check_eval_seeds(seeds: Iterable[int]) -> None:
    """Refuse any evaluation river seed outside ``EVAL_RIVER_SEEDS``."""
    check_split()
    for s in seeds:
        if s not in EVAL_RIVER_SEEDS:
            raise SeedSplitError(
                f"river seed {s} is not an evaluation seed "
                f"[{EVAL_RIVER_SEEDS.start}, {EVAL_RIVER_SEEDS.stop})"
            )


def train_river_seed(seed: int, index: int) -> int:
    """The ``index``-th training river of a run seeded ``seed`` (deterministic, in range)."""
    if seed < 0 or index < 0:
        raise SeedSplitError(f"seed and index must be non-negative, got {seed}, {index}")
    span = TRAIN_RIVER_SEEDS.stop - TRAIN_RIVER_SEEDS.start
    # A large odd stride walks the range without repeating for `span` draws and keeps
    # runs with different seeds on different rivers.
    return TRAIN_RIVER_SEEDS.start + (seed * 7_919 + index * 104_729) % span


def novice_eval_specs() -> list[EpisodeSpec]:
    """The 20 evaluation episodes reported in the novice's manifest."""
    specs = [
        EpisodeSpec(river_seed=r, ic_seed=i)
        for r in NOVICE_EVAL_RIVERS
        for i in range(NOVICE_EVAL_ICS_PER_RIVER)
    ]
    check_eval_seeds(s.river_seed for s in specs)
    return specs
