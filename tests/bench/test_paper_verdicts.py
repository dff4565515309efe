"""Every verdict of the paper report fails on a bad input, and no table mixes episode counts.

Each verdict is shown three ways on synthetic seed records: the claim true (holds), the
claim false (does not hold), and seeds that disagree on the sign (inconclusive).
"""

from __future__ import annotations

import copy
from typing import Any

import pytest

from bench.paper.analysis import AnalysisError, approved_agreement, build_results
from bench.paper.budget_tables import default_at_budget, sample_efficiency
from bench.paper.evaluations import final, paired
from bench.paper.report import render_report
from bench.paper.sweep import best_budgets
from core.learn import RetrainConfig
from tests.bench.paper_fakes import ALL_METHODS, BUDGETS, fake_config, fake_record

PAPER = ALL_METHODS[:7]
ALT = [1.0, -1.0, 1.0, -1.0, 1.0]  # a per-seed sign that the seeds disagree on


def _recs(n: int = 5, methods: list[str] = ALL_METHODS) -> list[dict[str, Any]]:
    return [fake_record(s, methods) for s in range(n)]


def _set(rec: dict[str, Any], name: str, value: float, spread: float = 0.0) -> None:
    """Every evaluation of ``name`` ("novice" or a method) on seed ``rec`` at ``value``
    (the five ICs ``value`` +- ``spread``), at any episode count."""
    ics = [value + spread * z for z in (-1.0, -0.5, 0.0, 0.5, 1.0)]
    if name == "novice":
        rec["novice"], rec["novice_episodes"] = ics, [[v, v] for v in ics]
        return
    res = rec["methods"][name]
    res["final"], res["final_episodes"] = list(ics), [[v, v] for v in ics]
    res["per_checkpoint"] = list(ics)
    res["sample_efficiency"]["rewards"] = {str(b): list(ics) for b in BUDGETS}


def _build(recs: list[dict[str, Any]], config: dict[str, Any] | None = None) -> dict[str, Any]:
    return build_results(
        {"conservative": recs}, ALL_METHODS, config or fake_config(), None, None, None
    )


def _claim(results: dict[str, Any], cid: str) -> str:
    g = results["by_overseer"]["conservative"]
    return str(next(c for c in g["claims"] if c["id"] == cid)["verdict"])


# ------------------------------------------------------------ episode counts never mix


def test_a_budget_table_refuses_cuts_flown_with_another_episode_count():
    recs = _recs(3)
    sample_efficiency(recs, ["IWR"], BUDGETS)  # consistent: fine
    recs[1]["methods"]["IWR"]["sample_efficiency"]["episodes"] = 2
    with pytest.raises(AnalysisError, match="mix evaluations of different episode counts"):
        sample_efficiency(recs, ["IWR"], BUDGETS)
    with pytest.raises(AnalysisError, match="mix"):
        default_at_budget(recs, "IWR", 150, 2.5)


def test_a_full_run_without_its_episodes_cannot_sit_in_a_budget_table():
    recs = _recs(3)
    del recs[0]["methods"]["IWR"]["final_episodes"]
    with pytest.raises(AnalysisError, match="episodes were not recorded"):
        sample_efficiency(recs, ["IWR"], BUDGETS)


def test_the_full_run_and_the_novice_are_read_at_the_cuts_episode_count():
    recs = _recs(3)
    se = sample_efficiency(recs, ["IWR"], BUDGETS)
    assert se["episodes"] == 1
    # The fakes' first episode is 0.5 above the two-episode mean.
    full = [sum(r["methods"]["IWR"]["final"]) / 5 + 0.5 for r in recs]
    assert se["methods"]["IWR"][-1]["per_seed_mean"] == pytest.approx(full)
    assert se["novice"]["mean"] == pytest.approx(sum(sum(r["novice"]) / 5 + 0.5 for r in recs) / 3)
    d = default_at_budget(recs, "IWR", 10_000, 2.5)  # above every count: the full runs
    assert d["per_seed_mean"] == pytest.approx(full) and d["episodes"] == 1


def test_the_bc_label_rows_must_share_the_methods_episode_count():
    recs = _recs(3)
    for r in recs:
        r["ceilings"]["bc_frozen_budget"] = {str(b): [1.0] * 5 for b in BUDGETS}
    assert sample_efficiency(recs, ["IWR"], BUDGETS)["bc_labels"]
    for r in recs:
        r["ceilings"]["episodes"] = 2
    with pytest.raises(AnalysisError, match="mix"):
        sample_efficiency(recs, ["IWR"], BUDGETS)


def test_a_paired_difference_refuses_two_episode_counts():
    recs = _recs(3)
    two, one = final(recs, ["IWR"]), final(recs, ["IWR"], 1)
    assert two["IWR"]["episodes"] == 2 and one["novice"]["episodes"] == 1
    paired(two["IWR"], two["novice"])
    with pytest.raises(AnalysisError, match="2 and 1 episodes"):
        paired(two["IWR"], one["novice"])


# ------------------------------------------------------------ the acceptance targets


def _acceptance(recs: list[dict[str, Any]]) -> dict[str, Any]:
    results = _build(recs)
    return {a["id"]: a for a in results["acceptance"]}


def test_the_ratio_target_holds_fails_and_is_inconclusive_on_the_paired_difference():
    key = "default_2.5x_reported_conservative"
    recs = _recs()
    for k, r in enumerate(recs):
        _set(r, "novice", 10.0 + k)
        _set(r, "SPAR-HA", 30.0 + k + 0.3 * ALT[k])
    assert _acceptance(recs)[key]["verdict"] == "holds"
    for k, r in enumerate(recs):  # clearly better than the novice, but only 1.5x
        _set(r, "SPAR-HA", 15.0 + 1.5 * k + 0.3 * ALT[k])
    assert _acceptance(recs)[key]["verdict"] == "does not hold"
    # 2.7x on average, but two seeds carry it and three are below the novice: the
    # intervals' overlap said nothing here; the paired interval spans zero.
    for r, v in zip(recs, [60.0, 60.0, 5.0, 5.0, 5.0], strict=True):
        _set(r, "novice", 10.0)
        _set(r, "SPAR-HA", v)
    acc = _acceptance(recs)[key]
    assert acc["verdict"] == "inconclusive"
    assert "paired difference" in acc["evidence"] and "ratio 2.70" in acc["evidence"]


def test_the_online_target_holds_fails_and_is_inconclusive():
    recs = _recs()

    def judge(default_rates: list[float]) -> str:
        onl = []
        for r, rate in zip(recs, default_rates, strict=True):
            o = copy.deepcopy(r["online"])
            o["overseers"]["conservative"]["novice"]["last_two_sorties_rate"] = 0.4
            o["overseers"]["conservative"]["default"]["last_two_sorties_rate"] = rate
            onl.append(o)
        results = build_results({"conservative": recs}, ALL_METHODS, fake_config(), None, onl)
        return next(a for a in results["acceptance"] if a["id"] == "online_half_conservative")[
            "verdict"
        ]

    assert judge([0.05, 0.06, 0.05, 0.07, 0.06]) == "holds"
    assert judge([0.35, 0.36, 0.34, 0.37, 0.35]) == "does not hold"
    assert judge([0.05, 0.35, 0.05, 0.35, 0.05]) == "inconclusive"


# ------------------------------------------------------------ the paper's claims


def _ranked(recs: list[dict[str, Any]], others: float = -20.0) -> None:
    """Every paper method far below the novice + ``others`` (only the set ones compete)."""
    for r in recs:
        _set(r, "novice", 10.0)
        for m in ALL_METHODS:
            _set(r, m, 10.0 + others, spread=2.0)


def test_ranking_claims_are_inconclusive_when_the_seeds_disagree():
    recs = _recs()
    _ranked(recs)
    for k, r in enumerate(recs):
        _set(r, "SPAR-P", 20.0, spread=2.0)
        _set(r, "SPAR-D", 20.0 + ALT[k], spread=2.0)  # vs SPAR-P: mixed sign
        _set(r, "SPAR-H", 20.0 - ALT[k], spread=2.0 + 0.5 * ALT[k])  # vs SPAR-P: mixed
    results = _build(recs)
    for cid in ("spar_d_below_spar_p", "spar_p_second", "spar_h_highest_mean"):
        assert _claim(results, cid) == "inconclusive", cid
    assert _claim(results, "spar_h_lowest_std") == "inconclusive"


def test_spar_r_flat_holds_fails_and_is_inconclusive():
    recs = _recs()
    for r in recs:
        r["methods"]["SPAR-R"]["per_checkpoint"] = list(r["novice"])
    assert _claim(_build(recs), "spar_r_flat") == "holds"
    for r in recs:
        r["methods"]["SPAR-R"]["per_checkpoint"] = [v + 20 for v in r["novice"]]
    assert _claim(_build(recs), "spar_r_flat") == "does not hold"
    for k, r in enumerate(recs):  # large gains of both signs: flat is not shown
        r["methods"]["SPAR-R"]["per_checkpoint"] = [v + 8 * ALT[k] for v in r["novice"]]
    assert _claim(_build(recs), "spar_r_flat") == "inconclusive"


def test_reward_claims_are_inconclusive_when_the_seeds_disagree():
    recs = _recs()
    for k, r in enumerate(recs):
        for s in r["reward_estimates"].values():
            if isinstance(s, dict):
                s["novice"] = [0.0] * len(s["intervened"])
                s["spar_h_cp4"] = [ALT[k] if m else 0.0 for m in s["intervened"]]
    results = _build(recs)
    assert _claim(results, "r_phi_lifts_human") == "inconclusive"
    assert _claim(results, "r_phi_depresses_rejected") == "inconclusive"


# ------------------------------------------------------------ approvals vs the overseer


@pytest.mark.parametrize(
    ("shares", "verdict", "lesson"),
    [
        ([0.55, 0.57, 0.52, 0.56, 0.54], "holds", "mostly carry the overseer's own choice"),
        ([0.05, 0.06, 0.04, 0.05, 0.07], "does not hold", "mostly teach the novice's own"),
        ([0.2, 0.8, 0.3, 0.7, 0.5], "inconclusive", "not settled by these seeds"),
    ],
)
def test_the_approval_agreement_lesson_is_computed(shares, verdict, lesson):
    recs = _recs()
    for r, v in zip(recs, shares, strict=True):
        r["hitl"]["overall"]["approved_label_agreement"] = v
    results = _build(recs)
    agree = approved_agreement(results["by_overseer"]["conservative"]["table1"])
    assert agree is not None and agree["verdict"] == verdict
    assert lesson in render_report(results, {})


# ------------------------------------------------------------ at the best swept budget


def _sweep(best: dict[str, tuple[int, float]]) -> dict[str, Any]:
    return {
        "best": {
            m: {
                "label": f"{10 * spe} steps, lr {lr:g}",
                "steps_per_epoch": spe,
                "lr": lr,
                "mean": 1.0,
            }
            for m, (spe, lr) in best.items()
        }
    }


def test_best_budgets_mark_the_literal_point_and_skip_the_product_default():
    sweep = _sweep({"IWR": (50, 3e-4), "COACH": (1, 3e-4), "SPAR-HA": (20, 3e-4)})
    budgets = best_budgets(sweep, ALL_METHODS, RetrainConfig())
    assert set(budgets) == {"IWR", "COACH"}
    assert budgets["COACH"]["literal"] and not budgets["IWR"]["literal"]
    assert budgets["IWR"]["gradient_steps"] == 500
    assert best_budgets(None, ALL_METHODS, RetrainConfig()) == {}


def test_the_paper_methods_are_ranked_at_their_literal_and_their_best_budgets():
    recs = _recs()
    _ranked(recs, others=0.0)
    for k, r in enumerate(recs):
        _set(r, "IWR", 12.0 + 0.1 * k, spread=1.0)
        _set(r, "HG-DAgger", 15.0 + 0.1 * k, spread=1.0)
        at_best = copy.deepcopy(r["methods"]["IWR"])
        _set({"methods": {"IWR": at_best}}, "IWR", 30.0 + 0.2 * k, spread=1.0)
        r["methods_at_best"] = {"IWR": at_best}
    config = fake_config()
    config["best_budgets"] = best_budgets(
        _sweep({"IWR": (50, 3e-4), "HG-DAgger": (1, 3e-4)}), ALL_METHODS, RetrainConfig()
    )
    results = _build(recs, config)
    ab = results["by_overseer"]["conservative"]["at_best"]
    assert ab["methods"] == ["IWR", "HG-DAgger"]
    assert ab["ranking_literal"] == ["HG-DAgger", "IWR"] and ab["ranking"] == ["IWR", "HG-DAgger"]
    assert ab["versus_literal"]["IWR"]["verdict"] == "holds"
    assert ab["final"]["HG-DAgger"]["mean"] == pytest.approx(
        results["by_overseer"]["conservative"]["final"]["HG-DAgger"]["mean"]
    )
    report = render_report(results, {})
    assert "### The paper's methods at their best swept update budget" in report
    assert "Ranking at the literal budget: HG-DAgger, IWR; at the best swept budgets: IWR" in report
    for r in recs:  # a best budget that differs from the literal one, but no run at it
        r["methods_at_best"] = {}
    with pytest.raises(AnalysisError, match="no run at it was recorded"):
        _build(recs, config)
