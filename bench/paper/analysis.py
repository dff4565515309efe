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
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.stats import bootstrap_ci95, moving_average, sample_std, summarise

NOVICE = "novice"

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


def final(seeds: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Evaluation 2: Cp4 on all five ICs; mean, std (over ICs), CI95 (over seeds)."""
    out: dict[str, Any] = {}
    for name in [NOVICE, *methods]:
        if name == NOVICE:
            rewards = np.array([rec["novice"] for rec in seeds], dtype=np.float64)
        else:
            rewards = np.array([rec["methods"][name]["final"] for rec in seeds], dtype=np.float64)
        seed_means = rewards.mean(axis=1)  # (S,)
        seed_stds = np.array([sample_std(r) for r in rewards])  # (S,)
        out[name] = {
            "rewards": rewards.tolist(),
            "per_seed_mean": seed_means.tolist(),
            "per_seed_std": seed_stds.tolist(),
            "mean": float(seed_means.mean()),
            "std": float(seed_stds.mean()),
            "std_across_seeds": sample_std(seed_means),
            "ci95": list(bootstrap_ci95(seed_means, seed=_ci_seed("final", name))),
            "diverged_retrains": 0
            if name == NOVICE
            else sum(
                r.get("diverged") is not None
                for rec in seeds
                for r in rec["methods"][name]["retrain"]
            ),
        }
    return out


def ranking(final_stats: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    """Methods by final mean, best first; ties keep the order of ``methods``."""
    return sorted(methods, key=lambda m: -final_stats[m]["mean"])


def _fmt(x: float) -> str:
    return f"{x:.2f}"


def claims(
    final_stats: Mapping[str, Any], per_ckpt: Mapping[str, Any], methods: Sequence[str]
) -> list[dict[str, Any]]:
    """The paper's four claims about the final ranking, each judged from our numbers.

    ``holds`` is True / False, or None when a method the claim names was not run.
    """
    out: list[dict[str, Any]] = []
    has = set(methods)

    def need(*names: str) -> bool:
        return all(n in has for n in names)

    order = ranking(final_stats, methods)
    means = {m: final_stats[m]["mean"] for m in methods}
    stds = {m: final_stats[m]["std"] for m in methods}

    def rivals(target: str) -> list[str]:
        return [m for m in methods if m != target]

    def overlap(a: str, b: str) -> str:
        (alo, ahi), (blo, bhi) = final_stats[a]["ci95"], final_stats[b]["ci95"]
        word = "overlap" if not (alo > bhi or blo > ahi) else "do not overlap"
        return f"the CI95 of {a} and {b} {word}"

    # 1. SPAR-H highest final mean.
    c: dict[str, Any] = {"id": "spar_h_highest_mean", "claim": "SPAR-H has the highest final mean"}
    if need("SPAR-H") and rivals("SPAR-H"):
        best = max(rivals("SPAR-H"), key=lambda m: means[m])
        c["holds"] = bool(means["SPAR-H"] > means[best])
        lo, hi = final_stats["SPAR-H"]["ci95"]
        blo, bhi = final_stats[best]["ci95"]
        c["evidence"] = (
            f"SPAR-H {_fmt(means['SPAR-H'])} (CI95 [{_fmt(lo)}, {_fmt(hi)}]) vs best other "
            f"{best} {_fmt(means[best])} (CI95 [{_fmt(blo)}, {_fmt(bhi)}]); "
            + overlap("SPAR-H", best)
        )
    else:
        c["holds"] = None
        c["evidence"] = "needs SPAR-H and at least one other method"
    out.append(c)

    # 2. SPAR-H lowest std (the paper's error bar: spread over the five ICs).
    c = {"id": "spar_h_lowest_std", "claim": "SPAR-H has the lowest final std (over ICs)"}
    if need("SPAR-H") and rivals("SPAR-H"):
        low = min(rivals("SPAR-H"), key=lambda m: stds[m])
        c["holds"] = bool(stds["SPAR-H"] < stds[low])
        c["evidence"] = f"SPAR-H std {_fmt(stds['SPAR-H'])} vs lowest other {low} {_fmt(stds[low])}"
    else:
        c["holds"] = None
        c["evidence"] = "needs SPAR-H and at least one other method"
    out.append(c)

    # 3. SPAR-P second by final mean.
    c = {"id": "spar_p_second", "claim": "SPAR-P ranks second by final mean"}
    if need("SPAR-P") and len(methods) >= 2:
        rank = order.index("SPAR-P") + 1
        second = order[1]
        # A tie with the method placed second counts as second too.
        c["holds"] = bool(means["SPAR-P"] == means[second])
        c["evidence"] = (
            f"SPAR-P is rank {rank} of {len(order)} with {_fmt(means['SPAR-P'])}; ranking: "
            + ", ".join(f"{m} {_fmt(means[m])}" for m in order)
            + (f"; {overlap('SPAR-P', second)}" if second != "SPAR-P" else "")
        )
    else:
        c["holds"] = None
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
        c["holds"] = bool(lo <= 0.0 <= hi)
        c["evidence"] = (
            f"mean gain of SPAR-R's Cp_i over the novice on IC i: {_fmt(g['mean'])} "
            f"(CI95 [{_fmt(lo)}, {_fmt(hi)}], n={g['n']} seed x checkpoint pairs)"
        )
    else:
        c["holds"] = None
        c["evidence"] = "needs SPAR-R"
    out.append(c)

    # 5. SPAR-D below SPAR-P by final mean.
    c = {"id": "spar_d_below_spar_p", "claim": "SPAR-D's final mean is below SPAR-P's"}
    if need("SPAR-D", "SPAR-P"):
        c["holds"] = bool(means["SPAR-D"] < means["SPAR-P"])
        c["evidence"] = (
            f"SPAR-D {_fmt(means['SPAR-D'])} vs SPAR-P {_fmt(means['SPAR-P'])}; "
            + overlap("SPAR-D", "SPAR-P")
        )
    else:
        c["holds"] = None
        c["evidence"] = "needs SPAR-D and SPAR-P"
    out.append(c)
    for c in out:
        c["group"] = "issue"
    return out


def online(seeds: Sequence[Mapping[str, Any]], window: int) -> dict[str, Any] | None:
    """Online scenario: per-seed records, moving averages and summaries over seeds."""
    recs = [rec["online"] for rec in seeds if rec.get("online") is not None]
    if not recs:
        return None
    out: dict[str, Any] = {"window": window, "per_seed": [], "across_seeds": {}}
    for k, rec in enumerate(recs):
        # Only the first seed is drawn on the map; the others keep their numbers but not
        # their tracks, so results.json stays small.
        drop = set() if k == 0 else {"river"}
        entry: dict[str, Any] = {
            key: v for key, v in rec.items() if key not in {"spar_h", "novice", *drop}
        }
        for arm in ("spar_h", "novice"):
            flags = [f for sortie in rec[arm]["sorties"] for f in sortie["intervened"]]
            ma = moving_average(flags, window)
            half = len(ma) // 2
            sorties = rec[arm]["sorties"]
            if k > 0:
                sorties = [{key: v for key, v in s.items() if key != "xy"} for s in sorties]
            entry[arm] = {
                **rec[arm],
                "sorties": sorties,
                "moving_average": ma,
                "second_half_moving_average_mean": float(np.mean(ma[half:])) if ma else 0.0,
            }
        out["per_seed"].append(entry)
    for arm in ("spar_h", "novice"):
        out["across_seeds"][arm] = {
            "intervention_rate": _summary_dict(
                [e[arm]["intervention_rate"] for e in out["per_seed"]], "online", arm, "rate"
            ),
            "second_half_moving_average_mean": _summary_dict(
                [e[arm]["second_half_moving_average_mean"] for e in out["per_seed"]],
                "online",
                arm,
                "half",
            ),
            "reward": _summary_dict(
                [e[arm]["reward"] for e in out["per_seed"]], "online", arm, "reward"
            ),
        }
    return out


_SERIES = ("episode0_agent", "episode4_executed")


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
    ``change`` is Cp4's margin minus the novice's.
    """
    raws = [rec["reward_estimates"] for rec in seeds if rec.get("reward_estimates")]
    if not raws:
        return None
    first = raws[0]
    out: dict[str, Any] = {"seed": first["seed"], "per_seed": [], "across_seeds": {}}
    for key in _SERIES:
        out[key] = {**first[key], "margins": _margins(first[key])}
    for raw in raws:
        out["per_seed"].append({"seed": raw["seed"], **{k: _margins(raw[k]) for k in _SERIES}})
    for key in _SERIES:
        changes = [p[key]["change"] for p in out["per_seed"] if p[key] is not None]
        out["across_seeds"][key] = {
            "change": _summary_dict(changes, "r_phi", key) if changes else None,
            "seeds_with_margins": len(changes),
        }
    return out


def reward_claims(est: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The paper's two reward-estimator claims, judged over seeds from the margins."""
    specs = (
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
    )
    out = []
    for cid, key, sign, text in specs:
        c: dict[str, Any] = {"id": cid, "claim": text, "group": "reward_estimator"}
        summary = est["across_seeds"][key]["change"] if est else None
        if summary is None:
            c["holds"] = None
            c["evidence"] = "needs SPAR-H and episodes with both intervened and approved steps"
        else:
            assert est is not None
            per = [p[key]["change"] for p in est["per_seed"] if p[key] is not None]
            agree = sum(1 for v in per if sign * v > 0)
            c["holds"] = bool(sign * summary["mean"] > 0)
            c["evidence"] = (
                f"mean change of the margin {_fmt(summary['mean'])} (CI95 "
                f"[{_fmt(summary['ci95'][0])}, {_fmt(summary['ci95'][1])}]); in the claimed "
                f"direction on {agree} of {len(per)} seeds"
            )
        out.append(c)
    return out


def build_results(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], config: Mapping[str, Any]
) -> dict[str, Any]:
    """The whole ``results.json`` dict from the raw per-seed records."""
    if not seeds:
        raise AnalysisError("no seed records to analyse")
    for rec in seeds:
        missing = [m for m in methods if m not in rec["methods"]]
        if missing:
            raise AnalysisError(f"seed {rec['seed']} lacks methods {missing}")
    ckpt = per_checkpoint(seeds, methods)
    fin = final(seeds, methods)
    est = reward_estimates(seeds)
    return {
        "config": dict(config),
        "methods": list(methods),
        "table1": table1(seeds),
        "per_checkpoint": ckpt,
        "final": fin,
        "ranking": ranking(fin, methods),
        "claims": claims(fin, ckpt, methods) + reward_claims(est),
        "reward_estimates": est,
        "online": online(seeds, int(config.get("online_window", 50))),
        "seeds": [
            {k: v for k, v in rec.items() if k not in ("reward_estimates", "online")}
            for rec in seeds
        ],
    }
