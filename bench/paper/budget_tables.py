"""Final reward against the labels consumed: the sample-efficiency and BC label-budget
tables, and the product default at the acceptance's intervention cap.

Every cell of one table is an evaluation with the same number of sampled episodes per IC:
the budget cuts fly ``extra_eval_episodes``, so a budget at or above a seed's count (its
full run) is read from the first ``k`` recorded episodes of the main run's Cp4, and the
novice beside them likewise. ``one_episode_count`` refuses a table that would mix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.evaluations import (
    NOVICE,
    AnalysisError,
    ceiling_episodes,
    diff_record,
    final_at,
    novice_at,
    one_episode_count,
    paired,
    reward_stats,
)
from bench.paper.stats import paired_t_interval


def cut_episodes(rec: Mapping[str, Any], method: str) -> int | None:
    """Episodes per IC of ``method``'s budget cuts on seed ``rec`` (None: not recorded)."""
    se = rec["methods"][method].get("sample_efficiency") or {}
    k = se.get("episodes")
    return int(k) if k is not None else None


def table_episodes(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> int:
    """The one episode count of a budget table over ``methods`` and ``seeds``."""
    counts = {f"seed {r['seed']} {m}": cut_episodes(r, m) for r in seeds for m in methods}
    return one_episode_count(counts, "the budget table")


def within_budget(
    rec: Mapping[str, Any], method: str, budget: int, k: int
) -> tuple[list[float], int]:
    """Cp4 rewards of ``method`` using at most ``budget`` interventions, evaluated at ``k``
    episodes per IC, and how many interventions it used."""
    total = int(rec["hitl"]["overall"]["interventions"])
    res = rec["methods"][method]
    if budget >= total:
        return final_at(rec, res, k, method), total
    se = res.get("sample_efficiency") or {}
    cuts = se.get("rewards") or {}
    if str(budget) not in cuts:
        raise AnalysisError(
            f"seed {rec['seed']}: {method} has {total} interventions and no run cut at "
            f"{budget}; add {budget} to the settings' intervention_budgets"
        )
    one_episode_count(
        {f"{method} cut at {budget}": se.get("episodes"), "the table": k},
        f"seed {rec['seed']}'s budget cell",
    )
    return list(cuts[str(budget)]), budget


def sample_efficiency(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], budgets: Sequence[int]
) -> dict[str, Any]:
    """Final reward against the interventions consumed: per method, per budget and 'all',
    every cell at the table's one episode count (``episodes``), the novice beside them."""
    k = table_episodes(seeds, methods)
    out: dict[str, Any] = {"budgets": [*map(str, budgets), "all"], "episodes": k, "methods": {}}
    for m in methods:
        rows = []
        for b in [*budgets, None]:
            vals, used = [], []
            for rec in seeds:
                total = int(rec["hitl"]["overall"]["interventions"])
                r, n = within_budget(rec, m, b if b is not None else total, k)
                vals.append(r)
                used.append(n)
            st = reward_stats(vals, "sample_eff", m, str(b), episodes=k)
            rows.append(
                {
                    "budget": "all" if b is None else str(b),
                    "interventions_used": float(np.mean(used)),
                    "mean": st["mean"],
                    "ci95": st["ci95"],
                    "per_seed_mean": st["per_seed_mean"],
                }
            )
        out["methods"][m] = rows
    nov = reward_stats([novice_at(r, k) for r in seeds], NOVICE, episodes=k)
    out["novice"] = {"mean": nov["mean"], "ci95": nov["ci95"]}
    out["bc_labels"] = bc_label_budgets(seeds, budgets, k)
    return out


def bc_label_budgets(
    seeds: Sequence[Mapping[str, Any]], budgets: Sequence[int], k: int
) -> list[dict[str, Any]] | None:
    """Behaviour cloning of the overseer (GRU frozen) on n random labelled steps per budget
    n, then on every step ('all'): what as many labels as interventions could teach. Its
    row sits in the methods' table, so it must share their episode count ``k``."""
    if not all((r.get("ceilings") or {}).get("bc_frozen_budget") for r in seeds):
        return None
    one_episode_count(
        {"BC label budgets": ceiling_episodes(seeds), "the methods' cells": k},
        "the budget table",
    )
    rows = []
    for b in [*budgets, None]:
        if b is None:
            vals = [r["ceilings"]["bc_frozen"]["final"] for r in seeds]
            labels = float(np.mean([r["ceilings"]["bc_frozen"]["labels"] for r in seeds]))
        else:
            vals = [r["ceilings"]["bc_frozen_budget"][str(b)] for r in seeds]
            labels = float(b)
        st = reward_stats(vals, "bc_labels", str(b), episodes=k)
        rows.append(
            {
                "budget": "all" if b is None else str(b),
                "labels": labels,
                "mean": st["mean"],
                "ci95": st["ci95"],
                "per_seed_mean": st["per_seed_mean"],
            }
        )
    return rows


def default_at_budget(
    seeds: Sequence[Mapping[str, Any]], method: str, budget: int, ratio: float
) -> dict[str, Any]:
    """The method's Cp4 using at most ``budget`` interventions per seed against the novice,
    both at the budget table's episode count: the ratio of means, the paired t interval
    of the per-seed difference, and of the difference to ``ratio`` x the novice."""
    k = table_episodes(seeds, [method])
    rewards, used = zip(*(within_budget(r, method, budget, k) for r in seeds), strict=True)
    st = reward_stats(list(rewards), "budget", method, str(budget), episodes=k)
    nov = reward_stats([novice_at(r, k) for r in seeds], "budget", NOVICE, episodes=k)
    return {
        "method": method,
        "budget": budget,
        "episodes": k,
        "interventions_used": list(used),
        "mean": st["mean"],
        "ci95": st["ci95"],
        "per_seed_mean": st["per_seed_mean"],
        "novice_mean": nov["mean"],
        "novice_ci95": nov["ci95"],
        "novice_per_seed_mean": nov["per_seed_mean"],
        "ratio": st["mean"] / nov["mean"] if nov["mean"] > 0 else None,
        "target_ratio": ratio,
        "paired_difference": diff_record(paired(st, nov, "default at budget", method)),
        # d_i = m_i - ratio x novice_i: above zero on every plausible draw = the ratio met
        "difference_to_target": diff_record(
            paired_t_interval(st["per_seed_mean"], [ratio * v for v in nov["per_seed_mean"]])
        ),
    }
