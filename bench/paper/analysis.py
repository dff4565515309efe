"""From the raw per-seed records of the protocol to ``results.json``: statistics and claims.

Everything the report and the figures show is computed here, so that ``results.json``
holds every number of the report (report.py and figures.py only read this dict).

Definitions (also printed in the report):
- final ``mean``: mean over seeds of the per-seed mean episodic reward of Cp4 over the
  five ICs; ``std``: the paper's error bar, the standard deviation over the five ICs,
  averaged over seeds; ``std_across_seeds``: spread of the per-seed means; ``ci95``:
  percentile bootstrap interval of the mean, resampling seeds.
- per-checkpoint ``mean``/``std``/``ci95`` at Cp_i: over seeds, of the reward of Cp_i on IC i.
- SPAR-R is "flat" when the 95 % bootstrap interval of its per-checkpoint gain over the
  novice (pooled over seeds x checkpoints) contains zero.
- comparisons between two methods are paired: the bootstrap CI95 of the per-seed
  difference of final means (same seeds, same ICs, same sampling streams); a verdict is
  "holds" when that interval lies on the claimed side of zero, "does not hold" when it
  lies on the other side, "inconclusive" when it spans zero.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.stats import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    NOT_TESTED,
    Summary,
    bootstrap_ci95,
    direction_verdict,
    moving_average,
    paired_difference,
    sample_std,
    summarise,
)

NOVICE = "novice"
PAPER_METHODS = ("SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR", "HG-DAgger", "COACH")
CEILINGS = ("overseer_alone", "bc_frozen", "bc_unfrozen")
TARGET_RATIO = 2.5  # issue 9: the product default's final mean >= 2.5x the novice's
TARGET_INTERVENTIONS = 150  # ... using at most this many interventions per seed
ONLINE_TARGET_FRACTION = 0.5  # online: last two sorties' rate <= half the no-learning arm's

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


def _ci_seed(*parts: str) -> int:
    # A stable (process-independent) seed per statistic, unlike Python's salted hash().
    return zlib.crc32("/".join(parts).encode())


def _summary_dict(values: Sequence[float] | np.ndarray, *parts: str) -> dict[str, Any]:
    return summarise(values, seed=_ci_seed(*parts)).to_dict()


def table1(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """HITL demonstration statistics: the first seed's table, every seed's totals, summaries."""
    per_seed = []
    for rec in seeds:
        overall = rec["hitl"]["overall"]
        per_seed.append({"seed": rec["seed"], **overall})
    across = {
        key: _summary_dict([p[key] for p in per_seed], "table1", key)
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
                list(bootstrap_ci95(rewards[:, i], seed=_ci_seed("per_checkpoint", name, str(i))))
                for i in range(rewards.shape[1])
            ],
        }
        if name != NOVICE:
            gain = rewards - novice  # (S, 5)
            entry["gain_over_novice"] = _summary_dict(gain.ravel(), "gain", name)
            entry["checkpoints_above_novice"] = int((rewards.mean(0) > novice.mean(0)).sum())
        out[name] = entry
    return out


def _reward_stats(rewards_list: Sequence[Sequence[float]], *parts: str) -> dict[str, Any]:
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
        "ci95": list(bootstrap_ci95(seed_means, seed=_ci_seed(*parts))),
    }


def final(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Evaluation 2: Cp4 on all five ICs; mean, std (over ICs), CI95 (over seeds)."""
    out: dict[str, Any] = {}
    for name in [NOVICE, *methods]:
        if name == NOVICE:
            rewards = [rec["novice"] for rec in seeds]
        else:
            rewards = [rec["methods"][name]["final"] for rec in seeds]
        out[name] = _reward_stats(rewards, "final", name)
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
    out: dict[str, Any] = {NOVICE: _reward_stats([r["novice_heldout"] for r in seeds], "ho")}
    for name in methods:
        out[name] = _reward_stats([r["methods"][name]["heldout"] for r in seeds], "ho", name)
    if all(r.get("ceilings") for r in seeds):
        for name in CEILINGS:
            out[name] = _reward_stats([r["ceilings"][name]["heldout"] for r in seeds], "ho", name)
    return out


def ceilings(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The overseer alone and behaviour cloning of it, on the five ICs (final-style stats)."""
    if not all(r.get("ceilings") for r in seeds):
        return None
    out: dict[str, Any] = {}
    for name in CEILINGS:
        out[name] = _reward_stats([r["ceilings"][name]["final"] for r in seeds], "ceil", name)
        if name != "overseer_alone":
            out[name]["labels_per_seed"] = [r["ceilings"][name]["labels"] for r in seeds]
    return out


def _paired(a: Mapping[str, Any], b: Mapping[str, Any], *parts: str) -> Summary:
    return paired_difference(a["per_seed_mean"], b["per_seed_mean"], seed=_ci_seed(*parts))


def _diff_record(d: Summary, sign: int = 1) -> dict[str, Any]:
    return {**d.to_dict(), "verdict": direction_verdict(d, sign)}


def versus_novice(stats: Mapping[str, Any], names: Sequence[str], tag: str) -> dict[str, Any]:
    """Paired per-seed difference of each name's final mean against the novice's."""
    return {
        n: _diff_record(_paired(stats[n], stats[NOVICE], "vs_novice", tag, n))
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
            st = _reward_stats(vals, "sample_eff", m, str(b))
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
        st = _reward_stats(vals, "bc_labels", str(b))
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


def _fmt(x: float) -> str:
    return f"{x:.2f}"


def _verdict_fields(c: dict[str, Any], verdict: str) -> None:
    c["verdict"] = verdict
    c["holds"] = {HOLDS: True, FAILS: False}.get(verdict)


def claims(
    final_stats: Mapping[str, Any], per_ckpt: Mapping[str, Any], methods: Sequence[str]
) -> list[dict[str, Any]]:
    """The paper's claims about the final ranking, each judged from paired differences.

    ``verdict`` is holds / does not hold / inconclusive (the CI95 of the paired per-seed
    difference spans zero) / not tested (a method the claim names was not run); ``holds``
    is True / False / None accordingly.
    """
    out: list[dict[str, Any]] = []
    paper = [m for m in methods if m in PAPER_METHODS]
    has = set(paper)

    def need(*names: str) -> bool:
        return all(n in has for n in names)

    means = {m: final_stats[m]["mean"] for m in paper}

    def rivals(target: str) -> list[str]:
        return [m for m in paper if m != target]

    def diff(a: str, b: str) -> Summary:
        return _paired(final_stats[a], final_stats[b], "claim", a, b)

    def show(d: Summary) -> str:
        return f"{_fmt(d.mean)} (CI95 [{_fmt(d.ci95[0])}, {_fmt(d.ci95[1])}])"

    # 1. SPAR-H highest final mean.
    c: dict[str, Any] = {"id": "spar_h_highest_mean", "claim": "SPAR-H has the highest final mean"}
    if need("SPAR-H") and rivals("SPAR-H"):
        best = max(rivals("SPAR-H"), key=lambda m: means[m])
        d = diff("SPAR-H", best)
        _verdict_fields(c, direction_verdict(d))
        c["evidence"] = (
            f"SPAR-H {_fmt(means['SPAR-H'])} vs best other {best} {_fmt(means[best])}; "
            f"paired per-seed difference {show(d)}"
        )
    else:
        _verdict_fields(c, NOT_TESTED)
        c["evidence"] = "needs SPAR-H and at least one other method"
    out.append(c)

    # 2. SPAR-H lowest std (the paper's error bar: spread over the five ICs).
    c = {"id": "spar_h_lowest_std", "claim": "SPAR-H has the lowest final std (over ICs)"}
    if need("SPAR-H") and rivals("SPAR-H"):
        stds = {m: final_stats[m]["std"] for m in paper}
        low = min(rivals("SPAR-H"), key=lambda m: stds[m])
        d = paired_difference(
            final_stats[low]["per_seed_std"],
            final_stats["SPAR-H"]["per_seed_std"],
            seed=_ci_seed("claim", "std", low),
        )
        _verdict_fields(c, direction_verdict(d))
        c["evidence"] = (
            f"SPAR-H std {_fmt(stds['SPAR-H'])} vs lowest other {low} {_fmt(stds[low])}; "
            f"paired per-seed difference ({low} minus SPAR-H) {show(d)}"
        )
    else:
        _verdict_fields(c, NOT_TESTED)
        c["evidence"] = "needs SPAR-H and at least one other method"
    out.append(c)

    # 3. SPAR-P second by final mean: exactly one method clearly above it, the rest below.
    c = {"id": "spar_p_second", "claim": "SPAR-P ranks second by final mean"}
    if need("SPAR-P") and len(paper) >= 2:
        order = ranking(final_stats, paper)
        verdicts = {m: direction_verdict(diff(m, "SPAR-P")) for m in rivals("SPAR-P")}
        above = sum(v == HOLDS for v in verdicts.values())
        below = sum(v == FAILS for v in verdicts.values())
        n_other = len(verdicts)
        if above == 1 and below == n_other - 1:
            verdict = HOLDS
        elif above >= 2 or below == n_other:
            verdict = FAILS
        else:
            verdict = INCONCLUSIVE
        _verdict_fields(c, verdict)
        c["evidence"] = (
            f"SPAR-P is rank {order.index('SPAR-P') + 1} of {len(order)} with "
            f"{_fmt(means['SPAR-P'])}; clearly above it (paired CI95 > 0): {above}, clearly "
            f"below: {below}, of {n_other}; ranking: "
            + ", ".join(f"{m} {_fmt(means[m])}" for m in order)
        )
    else:
        _verdict_fields(c, NOT_TESTED)
        c["evidence"] = "needs SPAR-P and at least one other method"
    out.append(c)

    # 4. SPAR-R flat in gain over the novice (per-checkpoint evaluation).
    c = {
        "id": "spar_r_flat",
        "claim": "SPAR-R is flat: no clear per-checkpoint gain over the novice",
    }
    if need("SPAR-R"):
        g = per_ckpt["SPAR-R"]["gain_over_novice"]
        lo, hi = g["ci95"]
        # A claim of no effect: it holds while the interval contains zero.
        _verdict_fields(c, HOLDS if lo <= 0.0 <= hi else FAILS)
        c["evidence"] = (
            f"mean gain of SPAR-R's Cp_i over the novice on IC i: {_fmt(g['mean'])} "
            f"(CI95 [{_fmt(lo)}, {_fmt(hi)}], n={g['n']} seed x checkpoint pairs)"
        )
    else:
        _verdict_fields(c, NOT_TESTED)
        c["evidence"] = "needs SPAR-R"
    out.append(c)

    # 5. SPAR-D below SPAR-P by final mean.
    c = {"id": "spar_d_below_spar_p", "claim": "SPAR-D's final mean is below SPAR-P's"}
    if need("SPAR-D", "SPAR-P"):
        d = diff("SPAR-P", "SPAR-D")
        _verdict_fields(c, direction_verdict(d))
        c["evidence"] = (
            f"SPAR-D {_fmt(means['SPAR-D'])} vs SPAR-P {_fmt(means['SPAR-P'])}; paired "
            f"per-seed difference (SPAR-P minus SPAR-D) {show(d)}"
        )
    else:
        _verdict_fields(c, NOT_TESTED)
        c["evidence"] = "needs SPAR-D and SPAR-P"
    out.append(c)
    for c in out:
        c["group"] = "issue"
    return out


def _online_arm(arm_rec: Mapping[str, Any], window: int, keep_xy: bool) -> dict[str, Any]:
    flags = [f for sortie in arm_rec["sorties"] for f in sortie["intervened"]]
    ma = moving_average(flags, window)
    half = len(ma) // 2
    sorties = arm_rec["sorties"]
    if not keep_xy:
        sorties = [{key: v for key, v in s.items() if key != "xy"} for s in sorties]
    return {
        **arm_rec,
        "sorties": sorties,
        "moving_average": ma,
        "second_half_moving_average_mean": float(np.mean(ma[half:])) if ma else 0.0,
    }


def online(seeds: Sequence[Mapping[str, Any]] | None, window: int) -> dict[str, Any] | None:
    """Online scenario, per overseer model: per-seed records, moving averages, summaries
    over seeds, and each learning arm against the novice on the last two sorties."""
    recs = [rec for rec in (seeds or []) if rec is not None]
    if not recs:
        return None
    models = list(recs[0]["overseers"])
    out: dict[str, Any] = {"window": window, "models": models, "per_seed": [], "by_overseer": {}}
    for k, rec in enumerate(recs):
        # Only the first seed is drawn on the map; the others keep their numbers but not
        # their tracks, so results.json stays small.
        entry: dict[str, Any] = {
            key: v for key, v in rec.items() if key != "overseers" and (k == 0 or key != "river")
        }
        entry["overseers"] = {
            model: {
                arm: _online_arm(arm_rec, window, keep_xy=k == 0)
                for arm, arm_rec in rec["overseers"][model].items()
            }
            for model in models
        }
        out["per_seed"].append(entry)
    for model in models:
        arms = list(recs[0]["overseers"][model])
        group: dict[str, Any] = {"arms": arms, "across_seeds": {}, "versus_novice": {}}
        per_seed = [e["overseers"][model] for e in out["per_seed"]]
        for arm in arms:
            group["across_seeds"][arm] = {
                key: _summary_dict([e[arm][key] for e in per_seed], "online", model, arm, key)
                for key in (
                    "intervention_rate",
                    "last_two_sorties_rate",
                    "second_half_moving_average_mean",
                    "reward",
                )
            }
        novice = [e[NOVICE]["last_two_sorties_rate"] for e in per_seed]
        for arm in arms:
            if arm == NOVICE:
                continue
            rates = [e[arm]["last_two_sorties_rate"] for e in per_seed]
            # The target: rate <= f x the novice's, i.e. rate - f x novice <= 0 per seed.
            d = paired_difference(
                rates,
                [ONLINE_TARGET_FRACTION * v for v in novice],
                seed=_ci_seed("online", model, arm, "target"),
            )
            group["versus_novice"][arm] = {
                "mean_rate": float(np.mean(rates)),
                "novice_mean_rate": float(np.mean(novice)),
                "fraction": ONLINE_TARGET_FRACTION,
                "difference_to_target": d.to_dict(),
                "verdict": direction_verdict(d, -1),
            }
        out["by_overseer"][model] = group
    return out


_SERIES = ("episode0_agent", "episode4_executed", "unfitted_agent", "unfitted_executed")


def _margins(series: Mapping[str, Any]) -> dict[str, Any] | None:
    """Mean R_phi at intervened and at approved steps per net; None without both kinds."""
    mask = np.asarray(series["intervened"], dtype=bool)
    if not mask.any() or mask.all():
        return None
    out: dict[str, Any] = {}
    for net in ("novice", "spar_h_cp4"):
        r = np.asarray(series[net], dtype=np.float64)
        on, off = float(r[mask].mean()), float(r[~mask].mean())
        out[net] = {"intervened": on, "approved": off, "difference": on - off}
    # How much retraining moved the margin: the quantity the paper's figures show.
    out["change"] = out["spar_h_cp4"]["difference"] - out["novice"]["difference"]
    return out


def reward_estimates(seeds: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """R_phi series of the first seed (for the figures) and the margins of every seed.

    The margin of a series is mean R_phi at intervened steps minus at approved steps;
    ``change`` is Cp4's margin minus the novice's. The ``unfitted`` series run along a
    HITL episode on the held-out river, which no reward head was fitted on.
    """
    raws = [rec["reward_estimates"] for rec in seeds if rec.get("reward_estimates")]
    if not raws:
        return None
    first = raws[0]
    keys = [k for k in _SERIES if all(k in raw for raw in raws)]
    out: dict[str, Any] = {
        "seed": first["seed"],
        "series": keys,
        "per_seed": [],
        "across_seeds": {},
    }
    for key in keys:
        out[key] = {**first[key], "margins": _margins(first[key])}
    for raw in raws:
        out["per_seed"].append({"seed": raw["seed"], **{k: _margins(raw[k]) for k in keys}})
    for key in keys:
        changes = [p[key]["change"] for p in out["per_seed"] if p[key] is not None]
        out["across_seeds"][key] = {
            "change": _summary_dict(changes, "r_phi", key) if changes else None,
            "seeds_with_margins": len(changes),
        }
    return out


_REWARD_CLAIMS = (
    (
        "r_phi_depresses_rejected",
        "episode0_agent",
        -1,
        "SPAR-H's Cp4 R_phi depresses the rejected agent proposals (episode 0, a^a): the "
        "intervened-minus-approved margin falls from the novice to Cp4",
    ),
    (
        "r_phi_lifts_human",
        "episode4_executed",
        1,
        "SPAR-H's Cp4 R_phi lifts the executed human actions (episode 4, a^e): the "
        "intervened-minus-approved margin rises from the novice to Cp4",
    ),
    (
        "r_phi_depresses_rejected_unfitted",
        "unfitted_agent",
        -1,
        "The same on an episode no reward head was fitted on (held-out river, a^a): the "
        "margin falls from the novice to Cp4",
    ),
    (
        "r_phi_lifts_human_unfitted",
        "unfitted_executed",
        1,
        "The same on an episode no reward head was fitted on (held-out river, a^e): the "
        "margin rises from the novice to Cp4",
    ),
)


def reward_claims(est: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The paper's two reward-estimator claims, on the fitted episodes and on unfitted
    ones, each three-valued from the CI95 of the margin's change over seeds."""
    out = []
    for cid, key, sign, text in _REWARD_CLAIMS:
        c: dict[str, Any] = {"id": cid, "claim": text, "group": "reward_estimator"}
        summary = est["across_seeds"][key]["change"] if est and key in est["across_seeds"] else None
        if summary is None:
            _verdict_fields(c, NOT_TESTED)
            c["evidence"] = "needs SPAR-H and episodes with both intervened and approved steps"
        else:
            assert est is not None
            per = [p[key]["change"] for p in est["per_seed"] if p[key] is not None]
            agree = sum(1 for v in per if sign * v > 0)
            d = Summary(summary["n"], summary["mean"], summary["std"], tuple(summary["ci95"]))
            _verdict_fields(c, direction_verdict(d, sign))
            c["evidence"] = (
                f"mean change of the margin {_fmt(summary['mean'])} (CI95 "
                f"[{_fmt(summary['ci95'][0])}, {_fmt(summary['ci95'][1])}]); in the claimed "
                f"direction on {agree} of {len(per)} seeds"
            )
        out.append(c)
    return out


def analyse_group(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], budgets: Sequence[int]
) -> dict[str, Any]:
    """Everything about one overseer model's reported seeds."""
    for rec in seeds:
        missing = [m for m in methods if m not in rec["methods"]]
        if missing:
            raise AnalysisError(f"seed {rec['seed']} lacks methods {missing}")
    ckpt = per_checkpoint(seeds, methods)
    fin = final(seeds, methods)
    est = reward_estimates(seeds)
    ceil = ceilings(seeds)
    ho = heldout(seeds, methods)
    return {
        "table1": table1(seeds),
        "per_checkpoint": ckpt,
        "final": fin,
        "ranking": ranking(fin, methods),
        "versus_novice": versus_novice(fin, methods, "final"),
        "heldout": ho,
        "heldout_versus_novice": versus_novice(ho, [*methods, *CEILINGS], "heldout"),
        "ceilings": ceil,
        "ceilings_versus_novice": versus_novice({**fin, **(ceil or {})}, CEILINGS, "ceil"),
        "gap_closed": gap_closed(fin, ceil, methods),
        "sample_efficiency": sample_efficiency(seeds, methods, budgets),
        "claims": claims(fin, ckpt, methods) + reward_claims(est),
        "reward_estimates": est,
        "seeds": [{k: v for k, v in rec.items() if k != "reward_estimates"} for rec in seeds],
    }


def default_at_budget(
    seeds: Sequence[Mapping[str, Any]], method: str, budget: int
) -> dict[str, Any]:
    """The method's Cp4 using at most ``budget`` interventions per seed, against the novice."""
    rewards, used = zip(*(_within_budget(r, method, budget) for r in seeds), strict=True)
    st = _reward_stats(list(rewards), "budget", method, str(budget))
    nov = _reward_stats([r["novice"] for r in seeds], "budget", NOVICE)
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
            paired_difference(st["per_seed_mean"], nov["per_seed_mean"], seed=_ci_seed("b", method))
        ),
    }


def acceptance(
    by_overseer: Mapping[str, Any],
    further: Mapping[str, Any],
    onl: Mapping[str, Any] | None,
    default: str,
) -> list[dict[str, Any]]:
    """Issue 9's acceptance targets, each judged from the numbers (never by hand)."""
    out: list[dict[str, Any]] = []
    groups = [("reported", m, g["default_at_budget"]) for m, g in by_overseer.items()]
    groups += [("further", m, g["default_at_budget"]) for m, g in further.items()]
    for which, model, d in groups:
        if d is None:
            continue
        ok = d["ratio"] is not None and d["ratio"] >= TARGET_RATIO and not d["ci95_overlap"]
        out.append(
            {
                "id": f"default_{TARGET_RATIO}x_{which}_{model}",
                "criterion": f"{default} final mean >= {TARGET_RATIO}x the novice's, CI95 not "
                f"overlapping, <= {TARGET_INTERVENTIONS} interventions per seed ({which} "
                f"seeds, {model} overseer)",
                "verdict": HOLDS if ok else FAILS,
                "evidence": f"{default} {_fmt(d['mean'])} (CI95 [{_fmt(d['ci95'][0])}, "
                f"{_fmt(d['ci95'][1])}]) vs novice {_fmt(d['novice_mean'])} (CI95 "
                f"[{_fmt(d['novice_ci95'][0])}, {_fmt(d['novice_ci95'][1])}]): ratio "
                + (_fmt(d["ratio"]) if d["ratio"] is not None else "n/a")
                + f"; interventions used per seed {d['interventions_used']}",
            }
        )
    for model, g in (onl or {}).get("by_overseer", {}).items():
        v = g["versus_novice"].get("default")
        if v is None:
            continue
        dd = v["difference_to_target"]
        out.append(
            {
                "id": f"online_half_{model}",
                "criterion": f"online, {model} overseer: {default}'s intervention rate over "
                f"the last two sorties <= {v['fraction']} x the no-learning arm's",
                "verdict": v["verdict"],
                "evidence": f"{default} {_fmt(v['mean_rate'])} vs novice "
                f"{_fmt(v['novice_mean_rate'])}; per-seed rate minus {v['fraction']} x "
                f"novice's: {_fmt(dd['mean'])} (CI95 [{_fmt(dd['ci95'][0])}, "
                f"{_fmt(dd['ci95'][1])}])",
            }
        )
    return out


def sweep_view(sweep: Mapping[str, Any] | None, config: Mapping[str, Any]) -> dict[str, Any] | None:
    """The sweep's record with two checks: is the product default the sweep's choice, and
    were the sweep's seeds disjoint from every reported seed."""
    if sweep is None:
        return None
    choice = sweep.get("choice")
    pd = config.get("product_default") or {}
    cfg = pd.get("retrain", {})
    matches = bool(
        choice
        and choice["method"] == pd.get("method")
        and choice["steps_per_epoch"] == cfg.get("steps_per_epoch")
        and choice["lr"] == cfg.get("lr")
    )
    used = set(config.get("seeds", [])) | set(config.get("further_seeds", []))
    return {
        # Timing stays in timing.json: results.json is the same bytes on every machine.
        **{k: v for k, v in sweep.items() if k != "wall_s"},
        "product_default_is_choice": matches,
        "seeds_disjoint": not (used & set(sweep["seeds"])),
    }


def build_results(
    records: Mapping[str, Sequence[Mapping[str, Any]]],
    methods: Sequence[str],
    config: Mapping[str, Any],
    further: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
    online_records: Sequence[Mapping[str, Any]] | None = None,
    sweep: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The whole ``results.json`` dict from the raw per-seed records of each overseer model."""
    if not records or not any(records.values()):
        raise AnalysisError("no seed records to analyse")
    budgets = list(config.get("settings", {}).get("intervention_budgets", []))
    default = str((config.get("product_default") or {}).get("method", ""))
    by: dict[str, Any] = {}
    for k, (model, recs) in enumerate(records.items()):
        if not recs:
            continue
        # The first model runs every method; a later one may run a subset
        # (ProtocolSettings.model_methods), the same on every seed.
        names = list(methods) if k == 0 else [m for m in methods if m in recs[0]["methods"]]
        by[model] = {"methods": names, **analyse_group(recs, names, budgets)}
        by[model]["default_at_budget"] = (
            default_at_budget(recs, default, TARGET_INTERVENTIONS) if default in names else None
        )
    further_out: dict[str, Any] = {}
    for model, recs in (further or {}).items():
        if not recs:
            continue
        names = [m for m in recs[0]["methods"]]
        fin = final(recs, names)
        further_out[model] = {
            "seeds": [r["seed"] for r in recs],
            "final": fin,
            "versus_novice": versus_novice(fin, names, "further"),
            "heldout": heldout(recs, names),
            "hitl": [{"seed": r["seed"], **r["hitl"]["overall"]} for r in recs],
            "default_at_budget": default_at_budget(recs, default, TARGET_INTERVENTIONS)
            if default in names
            else None,
        }
    onl = online(online_records, int(config.get("online_window", 50)))
    return {
        "config": dict(config),
        "methods": list(methods),
        "by_overseer": by,
        "further": further_out,
        "online": onl,
        "acceptance": acceptance(by, further_out, onl, default),
        "sweep": sweep_view(sweep, config),
        "targets": {
            "ratio": TARGET_RATIO,
            "interventions": TARGET_INTERVENTIONS,
            "online_fraction": ONLINE_TARGET_FRACTION,
        },
    }
