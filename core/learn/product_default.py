"""The product's default retraining and query settings: what the worker and online mode use.

``spar worker`` runs ``retrain(checkpoint, buffer, *product_default())`` when a job names
no method. The method is SPAR-Q (``core.learn.spar_q``): the weighted likelihood of the
demonstrated motion on every label (interventions and answered queries), a preference
term where the motions differ and an anchor on sampled approvals, with a fixed gradient
budget over a bounded minibatch. Where each constant was chosen:

- method, update budget (gradient steps, lr), the FOCOPS ablation (``q_focops`` off)
  and the mirror images (``q_mirror`` on, ``core.learn.mirror``): by the product sweep
  on the protocol seeds reserved for choosing (``bench.paper.seeding.RESERVED_SEEDS``,
  190-199), never on the reported ones; its
  record is ``bench/results/paper/product_sweep.json`` and the paper report checks these
  constants against it (``bench.paper.product_analysis.product_choice_check``).
- query rule, label budget and minimum gap (``PRODUCT_DEFAULT_QUERIES``): the same sweep,
  the rule at equal label budgets against Q1 (random), the control; the label budget is
  the acceptance's 150 per seed; the gap is the shared API's default (5 steps).
- the approvals' minibatch cap ``q_max_approvals`` (256) and the anchor / preference
  weights were fixed a priori (the cap bounds the cost: ``bench/retrain.py`` shows the
  retrain flat from 846 to 6,768 steps), not tuned.

SPAR-HA (the previous default, ``PRODUCT_DEFAULT_HA_*``) keeps running beside it in
the paper report with the budget its own sweep chose (``sweep.json``).
"""

from __future__ import annotations

from typing import Final

from core.learn.methods import Method
from core.learn.retrain_types import RetrainConfig
from core.queries.types import QuerySettings

PRODUCT_DEFAULT_METHOD: Final = Method.SPAR_Q
# The product sweep's choice (see the module docstring): E x steps_per_epoch steps at lr.
PRODUCT_DEFAULT_EPOCHS: Final = 1
PRODUCT_DEFAULT_STEPS_PER_EPOCH: Final = 100
PRODUCT_DEFAULT_LR: Final = 3e-3
PRODUCT_DEFAULT_Q_FOCOPS: Final = False
PRODUCT_DEFAULT_Q_MIRROR: Final = True
PRODUCT_DEFAULT_QUERIES: Final = QuerySettings(rule="Q1", label_budget=150, min_gap=5)
# SPAR-HA's budget, chosen by the update-budget sweep (sweep.json) when it was the default.
PRODUCT_DEFAULT_HA_EPOCHS: Final = 10
PRODUCT_DEFAULT_HA_STEPS_PER_EPOCH: Final = 20
PRODUCT_DEFAULT_HA_LR: Final = 3e-4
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
        q_focops=PRODUCT_DEFAULT_Q_FOCOPS,
        q_mirror=PRODUCT_DEFAULT_Q_MIRROR,
    )


def spar_ha_config() -> RetrainConfig:
    """SPAR-HA's config (its sweep's budget), for running it beside the product default."""
    return RetrainConfig(
        epochs=PRODUCT_DEFAULT_HA_EPOCHS,
        steps_per_epoch=PRODUCT_DEFAULT_HA_STEPS_PER_EPOCH,
        lr=PRODUCT_DEFAULT_HA_LR,
    )


def product_default() -> tuple[Method, RetrainConfig]:
    """``(method, config)`` for ``retrain(checkpoint, buffer, method, config)``."""
    return PRODUCT_DEFAULT_METHOD, product_default_config()


def product_default_queries() -> QuerySettings:
    """The query settings a sortie gets when it names none (rule, label budget, gap)."""
    return PRODUCT_DEFAULT_QUERIES


def product_default_record() -> dict[str, object]:
    """JSON-ready record: the method's name, its retrain config and its query settings."""
    method, config = product_default()
    q = product_default_queries()
    return {
        "method": method.value,
        "retrain": config.to_dict(),
        "query_rule": q.rule,
        "label_budget": q.label_budget,
        "min_gap": q.min_gap,
    }
