"""The protocol's evaluations, summarised over seeds: the numbers the claims are judged on.

Per overseer model: the HITL table (Table 1), evaluation 1 (Cp_i on IC i), evaluation 2
(Cp4 on the five ICs), the held-out river, the ceilings (the overseer alone, behaviour
cloning of it) and the share of the gap to them each method closes, the paired
differences against the novice, and the final reward per intervention budget.

Every interval is a t interval (``bench.paper.stats``): one-sample on a mean over seeds,
paired on per-seed differences. None draws from a stream, so one statistic has one
interval in every table (the novice's interval is the same everywhere it appears) and a
re-render of the same records gives the same bytes.

Episode counts: an evaluation averages ``k`` sampled episodes per IC, the first ``k`` of
the same seeded streams. A table or a paired difference only ever combines evaluations
of one ``k`` (``one_episode_count``); the protocol records every episode of the main
evaluations (``final_episodes``, ``novice_episodes``), so the full run can be shown
beside the budget cuts at the cuts' ``k``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.stats import (
    Summary,
    direction_verdict,
    paired_t_interval,
    sample_std,
    summarise,
    t_interval,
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


def summary_dict(values: Sequence[float] | np.ndarray, *name: str) -> dict[str, Any]:
    """``summarise`` of ``values`` as a JSON-ready record. ``name`` names the statistic at
    the call site; a t interval draws from no stream, so nothing is seeded from it."""
    return summarise(values).to_dict()


def one_episode_count(counts: Mapping[str, int | None], what: str) -> int:
    """The one episode count per IC shared by every evaluation of a table (``counts``
    maps each cell to its count); ``AnalysisError`` if they differ or one is unknown.

    A table that mixed them would compare a mean over k episodes with one over k' != k:
    different noise, and (on a budget table) a budget effect that is an evaluation one."""
    seen = set(counts.values())
    if len(seen) != 1 or None in seen:
        shown = ", ".join(f"{k}: {v}" for k, v in counts.items())
        raise AnalysisError(f"{what} would mix evaluations of different episode counts ({shown})")
    (k,) = seen
    assert k is not None
    return int(k)


def first_episodes(per_ic: Sequence[Sequence[float]], k: int, what: str) -> list[float]:
    """Per IC, the mean of the first ``k`` recorded episodes (the evaluation at ``k``)."""
    if any(len(eps) < k for eps in per_ic):
        raise AnalysisError(f"{what}: fewer than {k} episodes recorded per IC")
    return [float(np.mean(eps[:k])) for eps in per_ic]


def novice_at(rec: Mapping[str, Any], k: int) -> list[float]:
    """The novice on the seed's five ICs, evaluated at ``k`` episodes per IC."""
    if "novice_episodes" not in rec:
        raise AnalysisError(f"seed {rec['seed']}: the novice's episodes were not recorded")
    return first_episodes(rec["novice_episodes"], k, f"seed {rec['seed']} novice")


def final_at(rec: Mapping[str, Any], res: Mapping[str, Any], k: int, name: str) -> list[float]:
    """A method's Cp4 (``res``) on the seed's five ICs, evaluated at ``k`` episodes per IC."""
    if "final_episodes" not in res:
        raise AnalysisError(f"seed {rec['seed']}: {name}'s Cp4 episodes were not recorded")
    return first_episodes(res["final_episodes"], k, f"seed {rec['seed']} {name}")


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
            "ci95": [list(t_interval(rewards[:, i])) for i in range(rewards.shape[1])],
        }
        if name != NOVICE:
            # One gain per seed (its mean over the checkpoints): the seeds are the
            # independent units; the checkpoints of one seed share its river and buffer.
            gain = (rewards - novice).mean(axis=1)  # (S,)
            entry["gain_over_novice"] = summary_dict(gain, "gain", name)
            entry["novice_mean"] = float(novice.mean())
            entry["checkpoints_above_novice"] = int((rewards.mean(0) > novice.mean(0)).sum())
        out[name] = entry
    return out


def reward_stats(
    rewards_list: Sequence[Sequence[float]], *name: str, episodes: int | None = None
) -> dict[str, Any]:
    """Rewards (seeds x ICs): per-seed means and stds, their means, the t CI95 over seeds,
    and the episodes per IC each reward averages (None: not recorded)."""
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
        "ci95": list(t_interval(seed_means)),
        "episodes": episodes,
    }


def _count(per_ic: Sequence[Sequence[float]] | None) -> int | None:
    """Episodes per IC of a recorded per-episode evaluation (None if not recorded)."""
    if not per_ic:
        return None
    counts = {len(eps) for eps in per_ic}
    return counts.pop() if len(counts) == 1 else None


def _main_count(seeds: Sequence[Mapping[str, Any]], name: str) -> int | None:
    counts = {
        _count(
            rec.get("novice_episodes")
            if name == NOVICE
            else rec["methods"][name].get("final_episodes")
        )
        for rec in seeds
    }
    return counts.pop() if len(counts) == 1 else None


def final(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], episodes: int | None = None
) -> dict[str, Any]:
    """Evaluation 2: Cp4 on all five ICs; mean, std (over ICs), CI95 (over seeds).

    ``episodes`` None: the evaluation as flown (``eval_episodes`` per IC); k: the first k
    recorded episodes per IC, to sit beside evaluations flown with k."""
    out: dict[str, Any] = {}
    for name in [NOVICE, *methods]:
        if episodes is not None:
            rewards = [
                novice_at(rec, episodes)
                if name == NOVICE
                else final_at(rec, rec["methods"][name], episodes, name)
                for rec in seeds
            ]
            count: int | None = episodes
        else:
            rewards = [
                rec["novice"] if name == NOVICE else rec["methods"][name]["final"] for rec in seeds
            ]
            count = _main_count(seeds, name)
        out[name] = reward_stats(rewards, "final", name, episodes=count)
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
    """Cp4 (and the novice, the ceilings) on the held-out ICs of a river no one trained on;
    all flown with ``extra_eval_episodes`` per IC (``heldout_episodes`` in the records)."""
    k = {rec.get("heldout_episodes") for rec in seeds}
    count = k.pop() if len(k) == 1 else None
    out: dict[str, Any] = {
        NOVICE: reward_stats([r["novice_heldout"] for r in seeds], "ho", episodes=count)
    }
    for name in methods:
        out[name] = reward_stats(
            [r["methods"][name]["heldout"] for r in seeds], "ho", name, episodes=count
        )
    if all(r.get("ceilings") for r in seeds):
        for name in CEILINGS:
            out[name] = reward_stats(
                [r["ceilings"][name]["heldout"] for r in seeds], "ho", name, episodes=count
            )
    return out


def ceiling_episodes(seeds: Sequence[Mapping[str, Any]]) -> int | None:
    """Episodes per IC of the ceilings' evaluations on the training ICs (one per run)."""
    k = {(r.get("ceilings") or {}).get("episodes") for r in seeds}
    return k.pop() if len(k) == 1 else None


def ceilings(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The overseer alone and behaviour cloning of it, on the five ICs (final-style stats)."""
    if not all(r.get("ceilings") for r in seeds):
        return None
    k = ceiling_episodes(seeds)
    out: dict[str, Any] = {}
    for name in CEILINGS:
        out[name] = reward_stats(
            [r["ceilings"][name]["final"] for r in seeds], "ceil", name, episodes=k
        )
        if name != "overseer_alone":
            out[name]["labels_per_seed"] = [r["ceilings"][name]["labels"] for r in seeds]
    return out


def paired(a: Mapping[str, Any], b: Mapping[str, Any], *name: str) -> Summary:
    """The paired t interval of the per-seed difference of two ``reward_stats``' means,
    a minus b; ``AnalysisError`` if they average different episode counts per IC."""
    if a.get("episodes") != b.get("episodes"):
        raise AnalysisError(
            f"{' '.join(name) or 'a paired difference'} would pair evaluations of "
            f"{a.get('episodes')} and {b.get('episodes')} episodes per IC"
        )
    return paired_t_interval(a["per_seed_mean"], b["per_seed_mean"])


def diff_record(d: Summary, sign: int = 1) -> dict[str, Any]:
    """A paired difference's record with its three-valued verdict on sign * d > 0."""
    return {**d.to_dict(), "verdict": direction_verdict(d, sign)}


def versus_novice(stats: Mapping[str, Any], names: Sequence[str], tag: str) -> dict[str, Any]:
    """Paired per-seed difference of each name's final mean against the novice's."""
    return {
        n: diff_record(paired(stats[n], stats[NOVICE], "vs_novice", tag, n))
        for n in names
        if n in stats
    }


def gap_closed(
    fin: Mapping[str, Any], ceil: Mapping[str, Any] | None, methods: Sequence[str]
) -> dict[str, Any] | None:
    """Share of the novice-to-ceiling gap each method closes: (m - novice) / (c - novice);
    ``fin`` must be evaluated at the ceilings' episode count (``AnalysisError`` if not)."""
    if not ceil:
        return None
    novice = fin[NOVICE]["mean"]
    out: dict[str, Any] = {}
    for c in CEILINGS:
        one_episode_count(
            {c: ceil[c].get("episodes"), NOVICE: fin[NOVICE].get("episodes")}, "the gap closed"
        )
        gap = ceil[c]["mean"] - novice
        out[c] = {
            "ceiling": ceil[c]["mean"],
            "gap": gap,
            "closed": {m: (fin[m]["mean"] - novice) / gap if gap > 0 else None for m in methods},
        }
    return out


def ranking(final_stats: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    """Methods by final mean, best first; ties keep the order of ``methods``."""
    return sorted(methods, key=lambda m: -final_stats[m]["mean"])
