"""The product protocol's statistics and acceptance, from its per-seed records.

Every comparison is a paired t-interval over seeds (``stats.paired_t_interval``) of
per-seed means over the seed's five ICs (held-out ICs and training ICs apart); a
verdict "holds" only when the whole interval lies on the claimed side. Every cell of a
group (novice, every arm at every budget, the random-label ceilings) is an evaluation
with one episode count per IC (``group_episodes`` refuses a group that would mix).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.paper.eval_noise import noise_summary
from bench.paper.evaluations import one_episode_count
from bench.paper.motion_recall import recall_summary
from bench.paper.product_endings import endings_view
from bench.paper.stats import paired_t_interval
from core.learn.product_default import product_default, product_default_record

TARGET_RATIO = 2.5
TARGET_LABELS = 150
ONLINE_FRACTION = 0.5
ONLINE_ARM = "default_queries"
WHERE = ("heldout", "final")  # held-out ICs first, training ICs beside them


def _per_seed(values: Sequence[Sequence[float]]) -> list[float]:
    return [float(np.mean(v)) for v in values]


def _versus(a: Sequence[float], b: Sequence[float]) -> dict[str, Any] | None:
    return paired_t_interval(a, b).to_dict() if len(a) == len(b) and len(a) > 0 else None


def arm_table(
    recs: Sequence[Mapping[str, Any]], arm: str, budgets: Sequence[int]
) -> dict[str, Any]:
    """Per budget and IC set: per-seed means, labels, the mean, paired vs the novice."""
    out: dict[str, Any] = {}
    for b in budgets:
        row: dict[str, Any] = {
            "labels": [r["arms"][arm]["budgets"][str(b)]["labels"] for r in recs]
        }
        for where in WHERE:
            per = _per_seed([r["arms"][arm]["budgets"][str(b)][where] for r in recs])
            nov = _per_seed([r["novice"][where] for r in recs])
            row[where] = {
                "per_seed": per,
                "mean": float(np.mean(per)),
                "ratio_to_novice": float(np.mean(per) / np.mean(nov)) if np.mean(nov) else None,
                "versus_novice": _versus(per, nov),
            }
        out[str(b)] = row
    return out


def _add_versus_q1(arms: dict[str, Any], budgets: Sequence[int]) -> None:
    if "Q1" not in arms:
        return
    for arm, table in arms.items():
        if arm == "Q1":
            continue
        for b in budgets:
            for where in WHERE:
                table[str(b)][where]["versus_Q1"] = _versus(
                    table[str(b)][where]["per_seed"], arms["Q1"][str(b)][where]["per_seed"]
                )


def group_episodes(recs: Sequence[Mapping[str, Any]]) -> int:
    """The one episode count per IC of a group's evaluations (``AnalysisError`` if mixed
    or unrecorded): a paired difference of means over k and k' != k episodes would
    compare different noise."""
    counts: dict[str, int | None] = {}
    for r in recs:
        counts[f"seed {r['seed']} novice"] = r["novice"].get("eval_episodes")
        for arm, res in r["arms"].items():
            counts[f"seed {r['seed']} {arm}"] = res.get("eval_episodes")
        if r.get("bc_random"):
            counts[f"seed {r['seed']} bc_random"] = r["bc_random"].get("eval_episodes")
    return one_episode_count(counts, "the product protocol's group")


def _query_agreement(recs: Sequence[Mapping[str, Any]], arm: str) -> dict[str, Any] | None:
    """Per seed the ``query_agreement`` of the arm's first and last HITL episode that
    asked, and their means; None when some seed has none (an arm without queries, or
    records from before it was kept)."""
    first, last = [], []
    for r in recs:
        shares = [e.get("query_agreement") for e in r["arms"][arm]["episodes"]]
        shares = [v for v in shares if v is not None]
        if not shares:
            return None
        first.append(float(shares[0]))
        last.append(float(shares[-1]))
    return {
        "first_per_seed": first,
        "last_per_seed": last,
        "first": float(np.mean(first)),
        "last": float(np.mean(last)),
    }


def group_view(
    recs: Sequence[Mapping[str, Any]],
    budgets: Sequence[int],
    alone: Mapping[int, Mapping[str, list[float]]] | None = None,
) -> dict[str, Any]:
    """One group of seeds (reported or further): novice, arms, ceilings."""
    arms = {arm: arm_table(recs, arm, budgets) for arm in recs[0]["arms"]}
    _add_versus_q1(arms, budgets)
    novice = {w: _per_seed([r["novice"][w] for r in recs]) for w in WHERE}
    out: dict[str, Any] = {
        "seeds": [r["seed"] for r in recs],
        "episodes": group_episodes(recs),
        "novice": {w: {"per_seed": v, "mean": float(np.mean(v))} for w, v in novice.items()},
        "arms": arms,
        "labels_per_seed": {
            arm: {str(b): t[str(b)]["labels"] for b in budgets} for arm, t in arms.items()
        },
    }
    agreement = {arm: a for arm in arms if (a := _query_agreement(recs, arm))}
    if agreement:
        out["query_agreement"] = agreement
    if recs[0].get("bc_random"):
        bc: dict[str, Any] = {}
        for b in budgets:
            bc[str(b)] = {}
            for where in WHERE:
                # Per seed: the mean over its draws of the mean over its ICs.
                per = [
                    float(np.mean([np.mean(d) for d in r["bc_random"][str(b)][where]]))
                    for r in recs
                ]
                bc[str(b)][where] = {
                    "per_seed": per,
                    "mean": float(np.mean(per)),
                    "draws": len(recs[0]["bc_random"][str(b)][where]),
                    "versus_novice": _versus(per, novice[where]),
                }
        out["bc_random"] = bc
    if alone:
        seeds = out["seeds"]
        if all(s in alone for s in seeds):
            out["overseer_alone"] = {
                w: {
                    "per_seed": (per := [float(np.mean(alone[s][w])) for s in seeds]),
                    "mean": float(np.mean(per)),
                }
                for w in WHERE
            }
    return out


def _target(
    table: Mapping[str, Any],
    where: str,
    label_budget: int,
    what: str,
    ceiling: float | None = None,
    scaling: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One ratio target; with ``ceiling`` (the overseer alone on the same ICs) the evidence
    also says how much of the novice-to-overseer gap the target and the default close, and
    with ``scaling`` (the sweep's ``label_scaling``) what more labels did on reserved seeds."""
    row = table[str(label_budget)]
    cell = row[where]
    ratio, vs = cell["ratio_to_novice"], cell["versus_novice"]
    labels_ok = all(n <= TARGET_LABELS for n in row["labels"])
    ok = ratio is not None and ratio >= TARGET_RATIO and vs is not None and vs["ci95"][0] > 0
    evidence = "no data"
    out: dict[str, Any] = {}
    if ratio is not None and vs is not None:
        evidence = (
            f"{cell['mean']:.2f} vs novice, ratio {ratio:.2f}x, difference {vs['mean']:.2f} "
            f"[{vs['ci95'][0]:.2f}, {vs['ci95'][1]:.2f}], labels {row['labels']}"
        )
        novice = cell["mean"] - vs["mean"]
        if ceiling is not None and ceiling > novice:
            gap = ceiling - novice
            out = {
                "overseer_alone": ceiling,
                "target_share_of_gap": (TARGET_RATIO - 1) * novice / gap,
                "share_of_gap": vs["mean"] / gap,
            }
            evidence += (
                f"; the overseer alone flies {ceiling:.2f} on these ICs, so {TARGET_RATIO}x the "
                f"novice ({TARGET_RATIO * novice:.2f}) means closing "
                f"{100 * out['target_share_of_gap']:.0f} % of the novice-to-overseer gap; the "
                f"default closes {100 * out['share_of_gap']:.0f} %"
            )
        if scaling:
            sv = scaling["versus_base"]
            evidence += (
                f"; on the reserved seeds {scaling['budget']} labels instead of "
                f"{scaling['base_budget']} change the default's score by {sv['mean']:+.2f} "
                f"[{sv['ci95'][0]:+.2f}, {sv['ci95'][1]:+.2f}]"
            )
            out["label_scaling"] = sv
    return {
        "criterion": f"{what}: product default's final mean >= {TARGET_RATIO}x the novice's "
        f"with <= {TARGET_LABELS} labels per seed, paired interval of the difference > 0",
        "verdict": "holds" if ok and labels_ok else "does not hold",
        "evidence": evidence,
        **out,
    }


def online_target(online: Mapping[str, Any] | None, model: str = "conservative") -> dict[str, Any]:
    """The online target on the querying arm: last-two-sorties rate <= 0.5x the novice's."""
    crit = (
        f"online (product default with queries): intervention rate of the last two sorties "
        f"<= {ONLINE_FRACTION}x the no-learning arm's, paired interval"
    )
    if not online or not online.get("per_seed"):
        return {"criterion": crit, "verdict": "not run", "evidence": "no online scenario"}
    per = [e["overseers"][model] for e in online["per_seed"] if model in e["overseers"]]
    if not per or ONLINE_ARM not in per[0]:
        return {"criterion": crit, "verdict": "not run", "evidence": f"no {ONLINE_ARM} arm"}
    rates = [e[ONLINE_ARM]["last_two_sorties_rate"] for e in per]
    novice = [e["novice"]["last_two_sorties_rate"] for e in per]
    half = [ONLINE_FRACTION * v for v in novice]
    d = paired_t_interval(rates, half)
    # The best any learner could do: no intervention at all in the last two sorties. When
    # even that interval reaches zero, the novice's own rates are too uneven across these
    # seeds for a paired test at this n to show the target, whatever the learner.
    floor = paired_t_interval([0.0] * len(novice), half)
    evidence = (
        f"{100 * np.mean(rates):.2f} % vs {100 * np.mean(novice):.2f} % without "
        f"learning; rate - {ONLINE_FRACTION} x novice {d.mean:.4f} [{d.ci95[0]:.4f}, "
        f"{d.ci95[1]:.4f}] over {d.n} seeds; with no intervention at all it would be "
        f"{floor.mean:.4f} [{floor.ci95[0]:.4f}, {floor.ci95[1]:.4f}]"
    )
    if floor.ci95[1] >= 0:
        evidence += ", so no learner can show the target on these seeds"
    return {
        "criterion": crit,
        "verdict": "holds" if d.ci95[1] < 0 else "does not hold",
        "evidence": evidence,
        "rates": rates,
        "novice_rates": novice,
        "no_intervention_interval": floor.to_dict(),
    }


def product_choice_check(sweep: Mapping[str, Any] | None) -> dict[str, Any]:
    """Do ``core.learn.product_default``'s constants equal the product sweep's choice,
    and was the sweep run on reserved seeds only?"""
    if sweep is None:
        return {"recorded": False, "matches": False, "detail": "no product_sweep.json"}
    choice = sweep["choice"]
    record = product_default_record()
    _, cfg = product_default()
    mine = {
        "method": record["method"],
        "query_rule": record["query_rule"],
        "label_budget": record["label_budget"],
        "min_gap": record["min_gap"],
        "retrain": {k: cfg.to_dict()[k] for k in choice["retrain"]},
    }
    want = {k: choice[k] for k in mine}
    from bench.paper.seeding import RESERVED_SEEDS

    reserved = all(s in RESERVED_SEEDS for s in sweep["seeds"])
    return {
        "recorded": True,
        "matches": mine == want and reserved,
        "constants": mine,
        "choice": want,
        "sweep_seeds": sweep["seeds"],
        "sweep_seeds_reserved": reserved,
        "quick": bool(sweep.get("quick")),
    }


def rule_target(sweep: Mapping[str, Any] | None) -> dict[str, Any]:
    """The product default's rule beats Q1 at 150 labels on the reserved seeds, or is Q1."""
    crit = (
        "the product default's query rule beats Q1 at the largest budget on the reserved "
        "seeds, or Q1 is the default"
    )
    rule = product_default_record()["query_rule"]
    if rule == "Q1":
        return {
            "criterion": crit,
            "verdict": "holds",
            "evidence": "Q1 (the control) is the default",
        }
    if sweep is None or rule not in sweep["table"]:
        return {
            "criterion": crit,
            "verdict": "does not hold",
            "evidence": "no sweep record of the rule",
        }
    top = str(max(sweep["budgets"]))
    vs = sweep["table"][rule][top]["versus_Q1"]
    ok = vs["ci95"][0] > 0
    return {
        "criterion": crit,
        "verdict": "holds" if ok else "does not hold",
        "evidence": f"{rule} - Q1 at {top} labels: {vs['mean']:.2f} "
        f"[{vs['ci95'][0]:.2f}, {vs['ci95'][1]:.2f}]",
    }


def analyse_product(
    records: Mapping[str, Sequence[Mapping[str, Any]]],
    settings: Mapping[str, Any],
    main_records: Mapping[str, Sequence[Mapping[str, Any]]] | None,
    online: Mapping[str, Any] | None,
    sweep: Mapping[str, Any] | None,
    noise: Mapping[str, Any] | None = None,
    recall: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``results["product"]``: both groups, the acceptance items, the choice check, the
    evaluation-noise record (``bench.paper.eval_noise``) with its check and the
    motion-recall record (``bench.paper.motion_recall``)."""
    budgets = list(settings["label_budgets"])
    alone: dict[int, dict[str, list[float]]] = {}
    alone_ends: dict[int, dict[str, dict[str, int]]] = {}
    main_alone = [
        (r, (r.get("ceilings") or {}).get("overseer_alone"))
        for g in (main_records or {}).values()
        for r in g
    ]
    # The further seeds fly it in the product protocol.
    product_alone = [(r, r.get("overseer_alone")) for g in records.values() for r in g]
    for r, oa in main_alone + product_alone:
        if oa:
            alone[int(r["seed"])] = {"final": oa["final"], "heldout": oa["heldout"]}
            if "end_reasons" in oa:
                alone_ends[int(r["seed"])] = oa["end_reasons"]
    out: dict[str, Any] = {"settings": dict(settings), "default": product_default_record()}
    rule = out["default"]["query_rule"]
    # The default's budget; a run without it (--quick's tiny budgets) checks its largest.
    top = int(out["default"]["label_budget"])
    if top not in budgets:
        top = max(budgets)
    for group in ("reported", "further"):
        recs = records.get(group) or []
        if recs:
            out[group] = group_view(recs, budgets, alone)
            endings = endings_view(recs, rule, top, alone_ends)
            if endings:
                out[group]["endings"] = endings
    acceptance: list[dict[str, Any]] = []
    further = out.get("further")
    if further and rule in further["arms"] and str(top) in further["arms"][rule]:
        table = further["arms"][rule]
        oa = further.get("overseer_alone")
        for where, what in (("heldout", "held-out ICs"), ("final", "training ICs")):
            ceiling = oa[where]["mean"] if oa else None
            acceptance.append(
                _target(
                    table,
                    where,
                    top,
                    f"further seeds, {what}",
                    ceiling=ceiling,
                    scaling=(sweep or {}).get("label_scaling"),
                )
            )
    acceptance.append(rule_target(sweep))
    acceptance.append(online_target(online))
    check = product_choice_check(sweep)
    acceptance.append(
        {
            "criterion": "the product default's constants are the product sweep's choice, "
            "made on reserved seeds only",
            "verdict": "holds" if check["matches"] else "does not hold",
            "evidence": f"constants {check.get('constants')}; choice {check.get('choice')}",
        }
    )
    out["acceptance"] = acceptance
    out["choice_check"] = check
    if sweep is not None:
        out["sweep"] = {k: v for k, v in sweep.items() if k != "records"}
    if noise is not None:
        # The count the groups flew (one each; the settings' when they differ).
        flown = {int(out[g]["episodes"]) for g in ("reported", "further") if g in out}
        count = flown.pop() if len(flown) == 1 else int(settings["eval_episodes"])
        # A sweep recorded before the product had its own count flew the paper's extra one.
        swept = (
            None if sweep is None else int((sweep.get("settings") or {}).get("eval_episodes", 1))
        )
        out["eval_noise"] = noise_summary(noise, count, swept)
    if recall is not None:
        out["motion_recall"] = recall_summary(recall)
    return out
