"""What a retrain job asks for, checked before it is queued: a method and its hyperparameters.

A job names a method (or none: the product default, ``core.learn.product_default``) and
overrides some hyperparameters. The overrides land on that method's own defaults (the
product default's budget for SPAR-HA, the paper's defaults for the seven), every value
is type- and range-checked, and the whole resolved config is what the job records, so a
job replays the same way even if a default changes later.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, Final

from core.learn.methods import Method
from core.learn.product_default import (
    PRODUCT_DEFAULT_METHOD,
    product_default_config,
    spar_ha_config,
)
from core.learn.retrain_types import RetrainConfig, RetrainConfigError

# Ceilings a queued job may ask for: a bigger budget is almost surely a typo, and one job
# must not hold a worker for hours.
MAX_GRADIENT_STEPS: Final = 20_000  # epochs x steps_per_epoch
MAX_LR: Final = 1.0

_FIELDS = {f.name: f for f in fields(RetrainConfig)}


@dataclass(frozen=True)
class RetrainSpec:
    """A checked retrain request: the method and the full resolved hyperparameters."""

    method: Method
    config: RetrainConfig


def method_defaults(method: Method) -> RetrainConfig:
    """The hyperparameters a method runs with when a job overrides none."""
    if method is PRODUCT_DEFAULT_METHOD:
        return product_default_config()
    if method is Method.SPAR_HA:  # the previous default keeps the budget its sweep chose
        return spar_ha_config()
    return RetrainConfig()


def resolve_retrain_spec(
    method: str | Method | None, hyperparams: Mapping[str, Any] | None = None
) -> RetrainSpec:
    """Check a request; ``UnknownMethodError`` / ``RetrainConfigError`` say what is wrong."""
    m = PRODUCT_DEFAULT_METHOD if method is None else Method.parse(method)
    overrides = dict(hyperparams or {})
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise RetrainConfigError(
            f"unknown hyperparameters {unknown}; known: {', '.join(sorted(_FIELDS))}"
        )
    base = method_defaults(m)
    overrides = {n: _checked(n, v, type(getattr(base, n))) for n, v in overrides.items()}
    config = replace(base, **overrides)  # RetrainConfig.__post_init__ checks the ranges
    if config.epochs * config.steps_per_epoch > MAX_GRADIENT_STEPS:
        raise RetrainConfigError(
            f"epochs x steps_per_epoch = {config.epochs * config.steps_per_epoch} exceeds"
            f" {MAX_GRADIENT_STEPS}"
        )
    if config.lr > MAX_LR:
        raise RetrainConfigError(f"lr must be <= {MAX_LR}, got {config.lr!r}")
    return RetrainSpec(m, config)


def _checked(name: str, value: Any, expected: type) -> Any:
    if expected is bool:
        ok = isinstance(value, bool)
    elif expected is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:  # float fields accept ints, never bools, and must be finite
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        ok = ok and math.isfinite(float(value))
    if not ok:
        raise RetrainConfigError(
            f"hyperparameter {name} must be a {'finite ' if expected is float else ''}"
            f"{expected.__name__}, got {value!r}"
        )
    return float(value) if expected is float else value
