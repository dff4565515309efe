"""The validation gate's settings, its held-out episodes and the record of one check.

``GateSettings`` says how strict and how large the gate is (``FULL_GATE`` the product's);
``gate_specs`` the fixed held-out ICs it flies; ``GateCheck`` one check's verdict and why.
The gate itself is ``core.learn.validation_gate``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any, Final

from core.learn.gate_statistics import GateRuleError, SequentialRule
from core.learn.seeds import EpisodeSpec, check_eval_seeds

# A band of the evaluation rivers kept for the gate: no benchmark reports on it, and
# pretraining never sees an evaluation river (core.learn.seeds).
GATE_RIVER_SEEDS: Final = range(900, 1_000)


class GateSettingsError(ValueError):
    """Gate settings out of range, or too few held-out rivers left."""


@dataclass(frozen=True)
class GateSettings:
    """How strict and how large the gate is.

    The default size is what fails a candidate 20 % worse on reward with a power of about
    0.9 against the shipped novice's spread (each report states its own power).
    """

    n_rivers: int = 16
    ics_per_river: int = 12
    preset: str = "medium"
    greedy: bool = False  # sampled flights, as sorties fly (see the module docstring)
    alpha: float = 0.05  # each check's one-sided level at the last look
    interim_alpha: float = 0.001  # decisive evidence: stops at an interim look
    relative_floor: float = 0.8  # candidate mean reward / coverage >= 0.8 x the reference's
    looks: int = 3
    detectable_drop: float = 0.2  # the drop whose detection power the report states
    power_simulations: int = 2_000
    shadow_sorties: int = 5  # recent sorties replayed for the shadow evaluation
    eval_seed: int = 0  # sampling stream of episode i: eval_seed + i, for both policies

    def __post_init__(self) -> None:
        for name in ("n_rivers", "ics_per_river", "power_simulations"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise GateSettingsError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.shadow_sorties, int) or self.shadow_sorties < 0:
            raise GateSettingsError(f"shadow_sorties must be >= 0, got {self.shadow_sorties!r}")
        if not (math.isfinite(self.detectable_drop) and 0.0 < self.detectable_drop <= 1.0):
            raise GateSettingsError(
                f"detectable_drop must be in (0, 1], got {self.detectable_drop!r}"
            )
        try:
            self.rule  # noqa: B018 -- builds (and so checks) the sequential rule
        except GateRuleError as exc:
            raise GateSettingsError(str(exc)) from exc

    @property
    def rule(self) -> SequentialRule:
        """The sequential rule these settings describe."""
        return SequentialRule(
            alpha=self.alpha,
            interim_alpha=self.interim_alpha,
            relative_floor=self.relative_floor,
            looks=self.looks,
        )

    @property
    def n_episodes(self) -> int:
        """Paired episodes at the last look."""
        return self.n_rivers * self.ics_per_river

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


FULL_GATE: Final = GateSettings()


def gate_specs(settings: GateSettings, exclude_rivers: Iterable[int] = ()) -> list[EpisodeSpec]:
    """The fixed held-out ICs: the first gate rivers no training sortie flew, ICs 0..k-1,
    IC-major, so that every look covers every river."""
    excluded = set(exclude_rivers)
    rivers = [r for r in GATE_RIVER_SEEDS if r not in excluded][: settings.n_rivers]
    if len(rivers) < settings.n_rivers:
        raise GateSettingsError(
            f"only {len(rivers)} gate rivers are not in the training data; need {settings.n_rivers}"
        )
    check_eval_seeds(rivers)
    return [EpisodeSpec(r, i) for i in range(settings.ics_per_river) for r in rivers]


@dataclass(frozen=True)
class GateCheck:
    """One check of the gate and why it passed or failed."""

    name: str
    passed: bool
    detail: str
