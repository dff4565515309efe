"""The product's default retraining: the method and settings the worker and online mode use.

``spar worker`` runs ``retrain(checkpoint, buffer, *product_default())`` when a job names
no method. The method is SPAR-HA (anchored SPAR-H, ``losses.spar_ha_loss``); its update
budget (gradient steps per retrain x learning rate) was chosen by the sweep of
``spar bench paper --sweep`` on the protocol seeds reserved for choosing
(``bench.paper.seeding.RESERVED_SEEDS``), never on the reported ones; the sweep's record
is ``bench/results/paper/sweep.json`` and the paper report checks that these constants
are the sweep's choice.
"""

from __future__ import annotations

from typing import Final

from core.learn.methods import Method
from core.learn.retrain_types import RetrainConfig

PRODUCT_DEFAULT_METHOD: Final = Method.SPAR_HA
# The sweep's choice (see the module docstring): E x steps_per_epoch gradient steps at lr.
PRODUCT_DEFAULT_EPOCHS: Final = 10
PRODUCT_DEFAULT_STEPS_PER_EPOCH: Final = 20
PRODUCT_DEFAULT_LR: Final = 3e-4
# The fewest usable interventions a worker retrains on (``core.learn.data_floor``): with
# SPAR-HA's holdout_fraction 0.2, 10 leave 8 to learn from and 2 held out for early
# stopping; below 5 none is held out and nothing bounds the update.
PRODUCT_DEFAULT_MIN_INTERVENTIONS: Final = 10


def product_default_config() -> RetrainConfig:
    """The retrain config of the product default (the shared defaults, budget as chosen)."""
    return RetrainConfig(
        epochs=PRODUCT_DEFAULT_EPOCHS,
        steps_per_epoch=PRODUCT_DEFAULT_STEPS_PER_EPOCH,
        lr=PRODUCT_DEFAULT_LR,
    )


def product_default() -> tuple[Method, RetrainConfig]:
    """``(method, config)`` for ``retrain(checkpoint, buffer, method, config)``."""
    return PRODUCT_DEFAULT_METHOD, product_default_config()


def product_default_record() -> dict[str, object]:
    """JSON-ready record: the method's name and its retrain config."""
    method, config = product_default()
    return {"method": method.value, "retrain": config.to_dict()}
