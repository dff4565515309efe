"""The protocol's evaluations, summarised over seeds: the numbers the claims are judged on.

Per overseer model: the HITL table (Table 1), evaluation 1 (Cp_i on IC i), evaluation 2
(Cp4 on the five ICs), the held-out river, the ceilings (the overseer alone, behaviour
cloning of it) and the share of the gap to them each method closes, the paired
differences against the novice, and the final reward per intervention budget. Every
bootstrap interval is seeded from the statistic's name (``ci_seed``), so a re-render of
the same records gives the same bytes.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.stats import (
    Summary,
    bootstrap_ci95,
    direction_verdict,
    paired_difference,
    sample_std,
    summarise,
)

NOVICE = "novice"
PAPER_METHODS = ("SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR", "HG-DAgger", "COACH")
CEILINGS = ("overseer_alone", "bc_frozen", "bc_unfrozen")

# The paper's table of HITL demonstration statistics (Results, Simulation), for comparison.
PAPER_TABLE1: dict[str, Any] = {
    "episodes": [
        {"episode": 0, "steps": 76, "interventions": 24, "intervention_rate": 24 / 76},
        {"episode": 1, "steps": 456, "interventions": 22, "intervention_rate": 22 / 456},
        {"episode": 2, "steps": 158, "interventions": 28, "intervention_rate": 28 / 158},
        {"episode": 3, "steps": 82, "interventions": 31, "intervention_rate": 31 / 82},
        {"episode": 4, "steps": 74, "interventions": 39, "intervention_rate": 39 / 74},
    ],
    "overall": {"steps": 846, "interventions": 144, "intervention_rate": 144 / 846},
}


class AnalysisError(ValueError):
    """Raw seed records that do not fit together (different methods, missing fields)."""


def ci_seed(*parts: str) -> int:
    """The bootstrap seed of the statistic named by ``parts``."""
    # A stable (process-independent) seed per statistic, unlike Python's salted hash().
    return zlib.crc32("/".join(parts).encode())


def summary_dict(values: Sequence[float] | np.ndarray, *parts: str) -> dict[str, Any]:
    """``summarise`` of ``values`` as a JSON-ready record, seeded by the statistic's name."""
    return summarise(values, seed=ci_seed(*parts)).to_dict()


def table1(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """HITL demonstration statistics: the first seed's table, every seed's totals, summaries."""
    per_seed = []
    for rec in seeds:
        overall = rec["hitl"]["overall"]
        per_seed.append({"seed": rec["seed"], **overall})
    across = {
        key: summary_dict([p[key] for p in per_seed], "table1", key)
        for key in ("steps", "interventions", "intervention_rate")
    }
    first = seeds[0]["hitl"]
    return {
        "first_seed": {
            "seed": seeds[0]["seed"],
            "episodes": first["episodes"],
            "overall": first["overall"],
        },
        "per_seed": per_seed,
        "across_seeds": across,
        "paper": PAPER_TABLE1,
    }


def per_checkpoint(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Evaluation 1: Cp_i on IC i (and the novice on IC i), summarised over seeds per i."""
    out: dict[str, Any] = {}
    novice = np.array([rec["novice"] for rec in seeds], dtype=np.float64)  # (S, 5)
    for name in [NOVICE, *methods]:
        if name == NOVICE:
            rewards = novice
        else:
            rewards = np.array(
                [rec["methods"][name]["per_checkpoint"] for rec in seeds], dtype=np.float64
            )  # (S, 5)
        entry: dict[str, Any] = {
            "reward": rewards.tolist(),
            "mean": rewards.mean(axis=0).tolist(),
            "std": [sample_std(rewards[:, i]) for i in range(rewards.shape[1])],
            "ci95": [
                list(bootstrap_ci95(rewards[:, i], seed=ci_seed("per_checkpoint", name, str(i))))
                for i in range(rewards.shape[1])
            ],
        }
        if name != NOVICE:
            gain = rewards - novice  # (S, 5)
            entry["gain_over_novice"] = summary_dict(gain.ravel(), "gain", name)
            entry["checkpoints_above_novice"] = int((rewards.mean(0) > novice.mean(0)).sum())
        out[name] = entry
    return out


def reward_stats(rewards_list: Sequence[Sequence[float]], *parts: str) -> dict[str, Any]:
    """Rewards (seeds x ICs): per-seed means and stds, their means, the CI95 over seeds."""
    rewards = np.array(rewards_list, dtype=np.float64)  # (S, ICs)
    seed_means = rewards.mean(axis=1)  # (S,)
    seed_stds = np.array([sample_std(r) for r in rewards])  # (S,)
    return {
        "rewards": rewards.tolist(),
        "per_seed_mean": seed_means.tolist(),
        "per_seed_std": seed_stds.tolist(),
        "mean": float(seed_means.mean()),
        "std": float(seed_stds.mean()),
        "std_across_seeds": sample_std(seed_means),
        "ci95": list(bootstrap_ci95(seed_means, seed=ci_seed(*parts))),
    }


def final(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Evaluation 2: Cp4 on all five ICs; mean, std (over ICs), CI95 (over seeds)."""
    out: dict[str, Any] = {}
    for name in [NOVICE, *methods]:
        if name == NOVICE:
            rewards = [rec["novice"] for rec in seeds]
        else:
            rewards = [rec["methods"][name]["final"] for rec in seeds]
        out[name] = reward_stats(rewards, "final", name)
        out[name]["diverged_retrains"] = (
            0
            if name == NOVICE
            else sum(
                r.get("diverged") is not None
                for rec in seeds
                for r in rec["methods"][name]["retrain"]
            )
        )
    return out


def heldout(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Cp4 (and the novice, the ceilings) on the held-out ICs of a river no one trained on."""
    out: dict[str, Any] = {NOVICE: reward_stats([r["novice_heldout"] for r in seeds], "ho")}
    for name in methods:
        out[name] = reward_stats([r["methods"][name]["heldout"] for r in seeds], "ho", name)
    if all(r.get("ceilings") for r in seeds):
        for name in CEILINGS:
            out[name] = reward_stats([r["ceilings"][name]["heldout"] for r in seeds], "ho", name)
    return out


def ceilings(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The overseer alone and behaviour cloning of it, on the five ICs (final-style stats)."""
    if not all(r.get("ceilings") for r in seeds):
        return None
    out: dict[str, Any] = {}
    for name in CEILINGS:
        out[name] = reward_stats([r["ceilings"][name]["final"] for r in seeds], "ceil", name)
        if name != "overseer_alone":
            out[name]["labels_per_seed"] = [r["ceilings"][name]["labels"] for r in seeds]
    return out


def paired(a: Mapping[str, Any], b: Mapping[str, Any], *parts: str) -> Summary:
    """The paired per-seed difference of two ``reward_stats``' means, a minus b."""
    return paired_difference(a["per_seed_mean"], b["per_seed_mean"], seed=ci_seed(*parts))


def _diff_record(d: Summary, sign: int = 1) -> dict[str, Any]:
    return {**d.to_dict(), "verdict": direction_verdict(d, sign)}


def versus_novice(stats: Mapping[str, Any], names: Sequence[str], tag: str) -> dict[str, Any]:
    """Paired per-seed difference of each name's final mean against the novice's."""
    return {
        n: _diff_record(paired(stats[n], stats[NOVICE], "vs_novice", tag, n))
        for n in names
        if n in stats
    }


def gap_closed(
    fin: Mapping[str, Any], ceil: Mapping[str, Any] | None, methods: Sequence[str]
) -> dict[str, Any] | None:
    """Share of the novice-to-ceiling gap each method closes: (m - novice) / (c - novice)."""
    if not ceil:
        return None
    novice = fin[NOVICE]["mean"]
    out: dict[str, Any] = {}
    for c in CEILINGS:
        gap = ceil[c]["mean"] - novice
        out[c] = {
            "ceiling": ceil[c]["mean"],
            "gap": gap,
            "closed": {m: (fin[m]["mean"] - novice) / gap if gap > 0 else None for m in methods},
        }
    return out


def _within_budget(rec: Mapping[str, Any], method: str, budget: int) -> tuple[list[float], int]:
    """Cp4 rewards of ``method`` using at most ``budget`` interventions, and how many."""
    total = int(rec["hitl"]["overall"]["interventions"])
    res = rec["methods"][method]
    if budget >= total:
        return res["final"], total
    if str(budget) not in res["sample_efficiency"]:
        raise AnalysisError(
            f"seed {rec['seed']}: {method} has {total} interventions and no run cut at "
            f"{budget}; add {budget} to the settings' intervention_budgets"
        )
    return res["sample_efficiency"][str(budget)], budget


def sample_efficiency(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], budgets: Sequence[int]
) -> dict[str, Any]:
    """Final reward against the interventions consumed: per method, per budget and 'all'."""
    out: dict[str, Any] = {"budgets": [*map(str, budgets), "all"], "methods": {}}
    for m in methods:
        rows = []
        for b in [*budgets, None]:
            vals, used = [], []
            for rec in seeds:
                r, n = (
                    _within_budget(rec, m, b)
                    if b is not None
                    else (
                        rec["methods"][m]["final"],
                        int(rec["hitl"]["overall"]["interventions"]),
                    )
                )
                vals.append(r)
                used.append(n)
            st = reward_stats(vals, "sample_eff", m, str(b))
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
    out["bc_labels"] = _bc_label_budgets(seeds, budgets)
    return out


def _bc_label_budgets(
    seeds: Sequence[Mapping[str, Any]], budgets: Sequence[int]
) -> list[dict[str, Any]] | None:
    """Behaviour cloning of the overseer (GRU frozen) on n random labelled steps per budget
    n, then on every step ('all'): what as many labels as interventions could teach."""
    if not all((r.get("ceilings") or {}).get("bc_frozen_budget") for r in seeds):
        return None
    rows = []
    for b in [*budgets, None]:
        if b is None:
            vals = [r["ceilings"]["bc_frozen"]["final"] for r in seeds]
            labels = float(np.mean([r["ceilings"]["bc_frozen"]["labels"] for r in seeds]))
        else:
            vals = [r["ceilings"]["bc_frozen_budget"][str(b)] for r in seeds]
            labels = float(b)
        st = reward_stats(vals, "bc_labels", str(b))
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


def ranking(final_stats: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    """Methods by final mean, best first; ties keep the order of ``methods``."""
    return sorted(methods, key=lambda m: -final_stats[m]["mean"])


def default_at_budget(
    seeds: Sequence[Mapping[str, Any]], method: str, budget: int
) -> dict[str, Any]:
    """The method's Cp4 using at most ``budget`` interventions per seed, against the novice."""
    rewards, used = zip(*(_within_budget(r, method, budget) for r in seeds), strict=True)
    st = reward_stats(list(rewards), "budget", method, str(budget))
    nov = reward_stats([r["novice"] for r in seeds], "budget", NOVICE)
    (lo, hi), (nlo, nhi) = st["ci95"], nov["ci95"]
    return {
        "method": method,
        "budget": budget,
        "interventions_used": list(used),
        "mean": st["mean"],
        "ci95": st["ci95"],
        "per_seed_mean": st["per_seed_mean"],
        "novice_mean": nov["mean"],
        "novice_ci95": nov["ci95"],
        "ratio": st["mean"] / nov["mean"] if nov["mean"] > 0 else None,
        "ci95_overlap": not (lo > nhi or nlo > hi),
        "paired_difference": _diff_record(
            paired_difference(st["per_seed_mean"], nov["per_seed_mean"], seed=ci_seed("b", method))
        ),
    }
