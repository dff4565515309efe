"""From the raw per-seed records of the protocol to ``results.json``: statistics and claims.

Everything the report and the figures show is computed here and in the two modules this
one drives, so that ``results.json`` holds every number of the report (report.py and
figures.py only read this dict): ``evaluations`` summarises each evaluation over seeds,
``claims`` judges the paper's claims and issue 9's targets from those summaries, and this
module adds the online scenario and the reward-estimate series and assembles the whole.

Definitions (also printed in the report):
- final ``mean``: mean over seeds of the per-seed mean episodic reward of Cp4 over the
  five ICs; ``std``: the paper's error bar, the standard deviation over the five ICs,
  averaged over seeds; ``std_across_seeds``: spread of the per-seed means; ``ci95``:
  Student t interval of the mean over seeds (no resampling: one statistic, one interval).
- per-checkpoint ``mean``/``std``/``ci95`` at Cp_i: over seeds, of the reward of Cp_i on IC i.
- SPAR-R is "flat" when the t interval of its per-seed mean per-checkpoint gain over the
  novice lies within +-10 % of the novice's mean (an equivalence test).
- comparisons between two methods are paired: the paired t CI95 of the per-seed
  difference of final means (same seeds, same ICs, same sampling streams); a verdict is
  "holds" when that interval lies on the claimed side of zero, "does not hold" when it
  lies on the other side, "inconclusive" when it spans zero. The acceptance targets are
  judged on the same paired intervals, never on two intervals' overlap.
- a table, and a paired difference, only combine evaluations of one episode count per IC.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.at_best import at_best
from bench.paper.budget_tables import default_at_budget, sample_efficiency
from bench.paper.claims import (
    ONLINE_TARGET_FRACTION,
    TARGET_INTERVENTIONS,
    TARGET_RATIO,
    acceptance,
    claims,
    reward_claims,
)
from bench.paper.evaluations import (
    CEILINGS,
    NOVICE,
    AnalysisError,
    ceiling_episodes,
    ceilings,
    final,
    gap_closed,
    heldout,
    per_checkpoint,
    ranking,
    summary_dict,
    table1,
    versus_novice,
)
from bench.paper.stats import direction_verdict, moving_average, paired_t_interval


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
                key: summary_dict([e[arm][key] for e in per_seed], "online", model, arm, key)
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
            d = paired_t_interval(rates, [ONLINE_TARGET_FRACTION * v for v in novice])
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
            "change": summary_dict(changes, "r_phi", key) if changes else None,
            "seeds_with_margins": len(changes),
        }
    return out


# The share of approved steps flying the overseer's own motion is judged against a half:
# above it, an anchor on approvals mostly teaches the overseer's choice.
AGREEMENT_HALF = 0.5


def approved_agreement(table: Mapping[str, Any]) -> dict[str, Any] | None:
    """Per-seed ``approved_label_agreement`` (motion flown vs the overseer's motion), its t
    interval over seeds and the verdict on "more than half of the approved steps"."""
    vals = [
        float(p["approved_label_agreement"])
        for p in table["per_seed"]
        if p.get("approved_label_agreement") is not None
    ]
    if not vals:
        return None
    d = paired_t_interval(vals, [AGREEMENT_HALF] * len(vals))
    return {
        **summary_dict(vals, "approved_label_agreement"),
        "per_seed": vals,
        "threshold": AGREEMENT_HALF,
        "verdict": direction_verdict(d),
    }


def analyse_group(
    seeds: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    budgets: Sequence[int],
    best_budgets: Mapping[str, Any] | None = None,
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
    # The methods and the novice on the training ICs at the ceilings' episode count, so
    # the ceilings' table and its paired differences never mix evaluations.
    k = ceiling_episodes(seeds)
    base = final(seeds, methods, k) if ceil and k is not None else fin
    t1 = table1(seeds)
    return {
        "table1": t1,
        "approved_label_agreement": approved_agreement(t1),
        "per_checkpoint": ckpt,
        "final": fin,
        "ranking": ranking(fin, methods),
        "versus_novice": versus_novice(fin, methods, "final"),
        "heldout": ho,
        "heldout_versus_novice": versus_novice(ho, [*methods, *CEILINGS], "heldout"),
        "ceilings": ceil,
        "ceilings_baseline": base,
        "ceilings_versus_novice": versus_novice({**base, **(ceil or {})}, CEILINGS, "ceil"),
        "gap_closed": gap_closed(base, ceil, methods),
        "sample_efficiency": sample_efficiency(seeds, methods, budgets),
        "claims": claims(fin, ckpt, methods) + reward_claims(est),
        "reward_estimates": est,
        "at_best": at_best(seeds, methods, fin, ckpt, best_budgets),
        "seeds": [{k: v for k, v in rec.items() if k != "reward_estimates"} for rec in seeds],
    }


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
        best = config.get("best_budgets") if k == 0 else None
        by[model] = {"methods": names, **analyse_group(recs, names, budgets, best)}
        by[model]["default_at_budget"] = (
            default_at_budget(recs, default, TARGET_INTERVENTIONS, TARGET_RATIO)
            if default in names
            else None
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
            "default_at_budget": default_at_budget(
                recs, default, TARGET_INTERVENTIONS, TARGET_RATIO
            )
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
