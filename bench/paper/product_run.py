"""The product protocol's part of ``spar bench paper``: its tasks on the run's seeds.

On the reported seeds every arm of ``ProductSettings.rules`` flies with the product
default's learner (interventions only, +Q1, +Q2, +Q3), beside the novice on the same
ICs and the random-label BC ceiling; on the further seeds (which no choice used) the
product default alone flies with its chosen rule, beside the novice and the overseer
flying alone (the ceiling that says how far 2.5x the novice is from what the overseer
itself flies on those rivers). Tasks are one (seed, arm) each on the run's worker pool.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from bench.paper.product import (
    ProductSettings,
    product_frame,
    run_product_arm,
    run_product_ceilings,
    run_product_novice,
)
from bench.paper.protocol import ProtocolSettings, collect_hitl
from bench.paper.solo_flights import run_overseer_alone
from core.learn.product_default import product_default_queries

Submit = Callable[..., Future[Any]]


def _arm_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings, rule: str
) -> dict[str, Any]:
    hitl = product_frame(seed, settings, product.overseer_model)
    return run_product_arm(hitl, novice, settings, product, rule)


def _novice_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings
) -> dict[str, Any]:
    return run_product_novice(
        product_frame(seed, settings, product.overseer_model), novice, settings, product
    )


def _ceiling_task(
    seed: int, novice: Path, settings: ProtocolSettings, product: ProductSettings
) -> dict[str, Any]:
    hitl = collect_hitl(seed, novice, settings, product.overseer_model, record_labels=True)
    return run_product_ceilings(hitl, novice, settings, product)


def _alone_task(seed: int, settings: ProtocolSettings, product: ProductSettings) -> dict[str, Any]:
    return run_overseer_alone(product_frame(seed, settings, product.overseer_model), settings)


def submit_product(
    submit: Submit,
    seeds: Sequence[int],
    further_seeds: Sequence[int],
    novice: Path,
    settings: ProtocolSettings,
    product: ProductSettings,
) -> dict[str, Any]:
    """Submit every product task; returns the futures, keyed as ``collect_product`` reads."""
    rule = product_default_queries().rule
    futs: dict[str, Any] = {"reported": {}, "further": {}}
    for s in seeds:
        futs["reported"][s] = {
            "novice": submit(_novice_task, s, novice, settings, product),
            "arms": {r: submit(_arm_task, s, novice, settings, product, r) for r in product.rules},
            "bc_random": submit(_ceiling_task, s, novice, settings, product),
            "overseer_alone": None,  # the paper protocol's ceilings fly it on these seeds
        }
    for s in further_seeds:
        futs["further"][s] = {
            "novice": submit(_novice_task, s, novice, settings, product),
            "arms": {rule: submit(_arm_task, s, novice, settings, product, rule)},
            "bc_random": None,
            "overseer_alone": submit(_alone_task, s, settings, product),
        }
    return futs


def n_product_tasks(seeds: Sequence[int], further: Sequence[int], product: ProductSettings) -> int:
    """How many tasks ``submit_product`` submits (for the progress bar)."""
    return len(seeds) * (len(product.rules) + 2) + len(further) * 3


def collect_product(futs: dict[str, Any], on_done: Callable[[], None]) -> dict[str, Any]:
    """Wait for every product task; per group (reported, further) one record per seed."""

    def get(f: Future[Any] | None) -> Any:
        if f is None:
            return None
        out = f.result()
        on_done()
        return out

    records: dict[str, Any] = {}
    for group, by_seed in futs.items():
        records[group] = [
            {
                "seed": s,
                "novice": get(f["novice"]),
                "arms": {r: get(x) for r, x in f["arms"].items()},
                "bc_random": get(f["bc_random"]),
                "overseer_alone": get(f.get("overseer_alone")),
            }
            for s, f in sorted(by_seed.items())
        ]
    return records
