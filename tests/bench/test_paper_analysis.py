"""bench.paper.analysis, report and figures on synthetic seed records."""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest
from matplotlib.patches import Rectangle

from bench.paper.analysis import AnalysisError, build_results
from bench.paper.evaluations import PAPER_TABLE1
from bench.paper.figures import (
    figure_key,
    make_final,
    make_online_rate,
    make_per_checkpoint,
    make_reward_estimate,
    make_sample_efficiency,
    make_sweep,
    write_figures,
)
from bench.paper.report import render_report
from tests.bench.paper_fakes import ALL_METHODS, fake_config, fake_record

PAPER = ALL_METHODS[:7]


def _heights(fig) -> list[float]:
    return [float(b.get_height()) for b in fig.axes[0].patches if isinstance(b, Rectangle)]


def _ys(line) -> list[float]:
    return np.asarray(line.get_ydata(), dtype=float).tolist()


def _xs(line) -> list[float]:
    return np.asarray(line.get_xdata(), dtype=float).tolist()


def _claim(results, cid, model="conservative"):
    return next(c for c in results["by_overseer"][model]["claims"] if c["id"] == cid)


def _build(recs, methods=ALL_METHODS, config=None, sweep=None, further=None):
    return build_results(
        {"conservative": recs},
        methods,
        config or fake_config(),
        further,
        [r["online"] for r in recs],
        sweep,
    )


def _results(final_means=None, spread=None, methods=ALL_METHODS, n_seeds=3):
    recs = [fake_record(s, methods, final_means, spread) for s in range(n_seeds)]
    return _build(recs, methods), recs


def _group(results, model="conservative"):
    return results["by_overseer"][model]


def test_final_stats_are_computed_from_the_per_seed_rewards():
    results, recs = _results()
    f = _group(results)["final"]["IWR"]
    rewards = np.array([r["methods"]["IWR"]["final"] for r in recs])
    assert f["mean"] == pytest.approx(rewards.mean())
    assert f["std"] == pytest.approx(np.mean([np.std(r, ddof=1) for r in rewards]))
    assert f["std_across_seeds"] == pytest.approx(np.std(rewards.mean(1), ddof=1))
    lo, hi = f["ci95"]
    assert lo <= f["mean"] <= hi
    novice = np.array([r["novice"] for r in recs])
    assert _group(results)["per_checkpoint"]["novice"]["mean"] == pytest.approx(
        novice.mean(0).tolist()
    )
    # The paired comparison is over the per-seed differences, not two separate intervals.
    d = _group(results)["versus_novice"]["IWR"]
    assert d["mean"] == pytest.approx((rewards.mean(1) - novice.mean(1)).mean())


def test_claims_hold_when_the_numbers_say_so():
    means = {"SPAR-H": 30, "SPAR-P": 25, "IWR": 20, "HG-DAgger": 18, "COACH": 15}
    means |= {"SPAR-D": 12, "SPAR-R": 10, "SPAR-HA": 5}
    spread = {m: 3.0 for m in ALL_METHODS} | {"SPAR-H": 0.5}
    results, _ = _results(means, spread, n_seeds=5)
    assert _group(results)["ranking"][:2] == ["SPAR-H", "SPAR-P"]
    for cid in ("spar_h_highest_mean", "spar_h_lowest_std", "spar_p_second", "spar_d_below_spar_p"):
        assert _claim(results, cid)["verdict"] == "holds", cid
        assert _claim(results, cid)["holds"] is True


def test_claims_fail_when_the_numbers_say_so():
    means = {"SPAR-H": 10, "SPAR-P": 12, "SPAR-D": 40, "IWR": 20}
    spread = {m: 1.0 for m in ALL_METHODS} | {"SPAR-H": 6.0}
    results, _ = _results(means, spread)
    for cid in ("spar_h_highest_mean", "spar_h_lowest_std", "spar_p_second", "spar_d_below_spar_p"):
        assert _claim(results, cid)["verdict"] == "does not hold", cid
        assert _claim(results, cid)["holds"] is False
    assert "SPAR-D" in _claim(results, "spar_h_highest_mean")["evidence"]


def test_a_difference_whose_interval_spans_zero_is_inconclusive():
    # SPAR-H just above the rest on average but not on every seed: no ranking verdict.
    recs = [fake_record(s, PAPER) for s in range(4)]
    for k, r in enumerate(recs):
        base = list(r["methods"]["IWR"]["final"])
        for m in PAPER:
            r["methods"][m]["final"] = [v - 5.0 for v in base]
        r["methods"]["SPAR-H"]["final"] = [v + (0.5 if k % 2 else -0.3) for v in base]
        r["methods"]["IWR"]["final"] = base
    results = _build(recs, PAPER)
    c = _claim(results, "spar_h_highest_mean")
    assert c["verdict"] == "inconclusive" and c["holds"] is None
    assert "IWR" in c["evidence"]


def test_spar_r_flat_follows_the_gain_interval():
    recs = [fake_record(s, ALL_METHODS) for s in range(3)]
    for r in recs:  # SPAR-R exactly the novice: zero gain, flat
        r["methods"]["SPAR-R"]["per_checkpoint"] = list(r["novice"])
    assert _claim(_build(recs), "spar_r_flat")["holds"]
    for r in recs:  # a large, consistent gain: not flat
        r["methods"]["SPAR-R"]["per_checkpoint"] = [v + 20 for v in r["novice"]]
    assert not _claim(_build(recs), "spar_r_flat")["holds"]


def test_claims_about_methods_not_run_are_not_tested():
    results, _ = _results(methods=["IWR", "COACH"])
    assert all(c["verdict"] == "not tested" for c in _group(results)["claims"])
    assert _group(results)["reward_estimates"] is None


def test_records_missing_a_method_are_refused():
    recs = [fake_record(0, ["IWR"])]
    with pytest.raises(AnalysisError, match="COACH"):
        _build(recs, ["IWR", "COACH"])


def test_results_survive_a_strict_json_round_trip_unchanged():
    results, _ = _results()
    # allow_nan=False: a NaN or infinity anywhere is an error, not a silent 'NaN' token;
    # equality after the round trip: no tuple, numpy scalar or non-string key inside.
    text = json.dumps(results, sort_keys=True, allow_nan=False)
    assert json.loads(text) == results


def test_paper_table_constants_are_consistent_and_shown_beside_ours():
    eps, overall = PAPER_TABLE1["episodes"], PAPER_TABLE1["overall"]
    assert sum(e["steps"] for e in eps) == overall["steps"]
    assert sum(e["interventions"] for e in eps) == overall["interventions"]
    for e in [*eps, overall]:
        assert e["intervention_rate"] == pytest.approx(e["interventions"] / e["steps"])
    results, _ = _results()
    report = render_report(results, {})
    ours = _group(results)["table1"]["first_seed"]["episodes"]
    for mine, ref in zip(ours, eps, strict=True):
        row = next(
            line for line in report.splitlines() if line.startswith(f"| {mine['episode']} |")
        )
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == str(mine["steps"]) and cells[2] == str(mine["interventions"])
        rate = f"{100 * ref['intervention_rate']:.2f} %"
        assert cells[-1] == f"{ref['steps']} / {ref['interventions']} / {rate}"


def test_figures_draw_the_numbers_of_the_results(tmp_path):
    results, _ = _results()
    g = {**_group(results), "methods": results["methods"]}
    names = ["novice", *results["methods"]]
    assert _heights(make_final(g)) == pytest.approx([g["final"][n]["mean"] for n in names])
    expect = [v for n in names for v in g["per_checkpoint"][n]["mean"]]
    assert _heights(make_per_checkpoint(g)) == pytest.approx(expect)
    lines = make_sample_efficiency(g).axes[0].lines
    for m, rows in g["sample_efficiency"]["methods"].items():
        line = next(ln for ln in lines if ln.get_label() == m)
        assert _ys(line) == pytest.approx([r["mean"] for r in rows])
    series = g["reward_estimates"]["episode0_agent"]
    rl = make_reward_estimate(series, "t").axes[0].lines
    assert _ys(rl[0]) == pytest.approx(series["novice"])
    assert _ys(rl[1]) == pytest.approx(series["spar_h_cp4"])
    onl = make_online_rate(results["online"], "conservative", 0.23).axes[0]
    arm = results["online"]["per_seed"][0]["overseers"]["conservative"]["default"]
    line = next(ln for ln in onl.lines if str(ln.get_label()).startswith("product default"))
    assert _ys(line) == pytest.approx(arm["moving_average"])
    ref = next(ln for ln in onl.lines if "paper" in str(ln.get_label()))
    assert _ys(ref) == [0.23, 0.23]
    written = write_figures(results, tmp_path)
    assert figure_key("final", "conservative") in written
    for name in written.values():
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_sentences_follow_the_numbers():
    results, _ = _results()
    report = render_report(results, {})
    ours = _group(results)["table1"]["across_seeds"]["intervention_rate"]["mean"]
    assert ours > PAPER_TABLE1["overall"]["intervention_rate"]
    assert "learn from more corrections per step" in report
    fewer = copy.deepcopy(results)
    fewer["by_overseer"]["conservative"]["table1"]["across_seeds"]["intervention_rate"]["mean"] = (
        0.01
    )
    assert "learn from fewer corrections per step" in render_report(fewer, {})
    # The constants come from results.json, not from the report's code.
    assert "(intervals: Student t 95 %)" in report and "below 0.23" in report
    other = copy.deepcopy(results)
    other["config"]["intervals"] = "some other rule"
    other["config"]["paper_reference"]["field_second_half_rate_below"] = 0.31
    text = render_report(other, {})
    assert "(intervals: some other rule)" in text and "below 0.31" in text
    assert "below 0.23" not in text


def test_acceptance_is_computed_from_the_product_default_and_the_novice():
    means = {m: 10.0 for m in ALL_METHODS} | {"SPAR-HA": 40.0}
    spread = {m: 0.5 for m in ALL_METHODS}
    recs = [fake_record(s, ALL_METHODS, means, spread) for s in range(3)]
    results = _build(recs)
    acc = {a["id"]: a for a in results["acceptance"]}
    novice = np.mean([r["novice"] for r in recs])
    assert 40.0 / novice >= 2.5
    assert acc["default_2.5x_reported_conservative"]["verdict"] == "holds"
    low = [fake_record(s, ALL_METHODS, {"SPAR-HA": 12.0}, spread) for s in range(3)]
    acc = {a["id"]: a for a in _build(low)["acceptance"]}
    assert acc["default_2.5x_reported_conservative"]["verdict"] == "does not hold"
    # Online: the fake default arm intervenes far less than the novice arm.
    assert acc["online_half_conservative"]["verdict"] in ("holds", "inconclusive")


def test_sweep_view_checks_the_choice_and_the_seeds():
    sweep: dict[str, Any] = {
        "seeds": [190, 191],
        "choice": {"method": "SPAR-HA", "steps_per_epoch": 5, "lr": 3e-3},
        "grid": [],
        "table": {},
        "best": {},
    }
    recs = [fake_record(s, ALL_METHODS) for s in range(3)]
    view = _build(recs, sweep=sweep)["sweep"]
    assert view["product_default_is_choice"] and view["seeds_disjoint"]
    other = {**sweep, "seeds": [2, 190], "choice": {**sweep["choice"], "lr": 1e-3}}
    view = _build(recs, sweep=other)["sweep"]
    assert not view["product_default_is_choice"] and not view["seeds_disjoint"]


def test_sweep_figure_has_one_line_per_method_and_lr():
    sweep: dict[str, Any] = {
        "seeds": [190],
        "grid": [{"lr": 3e-4}, {"lr": 3e-3}],
        "novice": {"mean": 5.0},
        "table": {
            "IWR": [
                {"gradient_steps": 10, "lr": 3e-4, "mean": 4.0},
                {"gradient_steps": 50, "lr": 3e-4, "mean": 6.0},
                {"gradient_steps": 10, "lr": 3e-3, "mean": 7.0},
            ]
        },
    }
    lines = make_sweep(sweep).axes[0].lines
    slow = next(ln for ln in lines if ln.get_label() == "IWR, lr 0.0003")
    assert _xs(slow) == [10, 50] and _ys(slow) == [4.0, 6.0]


def test_reward_estimate_margins():
    results, recs = _results()
    s = recs[0]["reward_estimates"]["episode0_agent"]
    m = _group(results)["reward_estimates"]["episode0_agent"]["margins"]["spar_h_cp4"]
    r, mask = np.array(s["spar_h_cp4"]), np.array(s["intervened"])
    assert m["difference"] == pytest.approx(r[mask].mean() - r[~mask].mean())


def test_online_moving_average_and_last_two_sorties():
    results, recs = _results()
    onl = results["online"]["per_seed"][0]["overseers"]["conservative"]["spar_h"]
    sorties = recs[0]["online"]["overseers"]["conservative"]["spar_h"]["sorties"]
    flags = [f for s in sorties for f in s["intervened"]]
    assert len(onl["moving_average"]) == len(flags)
    assert onl["moving_average"][-1] == pytest.approx(np.mean(flags[-10:]))
    half = len(flags) // 2
    assert onl["second_half_moving_average_mean"] == pytest.approx(
        np.mean(onl["moving_average"][half:])
    )
    g = results["online"]["by_overseer"]["conservative"]
    v = g["versus_novice"]["default"]
    rates = [
        r["online"]["overseers"]["conservative"]["default"]["last_two_sorties_rate"] for r in recs
    ]
    assert v["mean_rate"] == pytest.approx(np.mean(rates))


def test_reward_estimator_claims_follow_the_margins():
    recs = [fake_record(s, ALL_METHODS) for s in range(5)]
    keys = ("episode0_agent", "episode4_executed", "unfitted_agent", "unfitted_executed")
    signs = {"episode0_agent": -1.0, "episode4_executed": 1.0}
    signs |= {"unfitted_agent": -1.0, "unfitted_executed": 1.0}
    for k, r in enumerate(recs):
        for key in keys:
            s = r["reward_estimates"][key]
            mask = np.array(s["intervened"])
            s["novice"] = [0.0] * len(mask)
            s["spar_h_cp4"] = np.where(mask, signs[key] * (1.0 + k), 0.0).tolist()
    results = _build(recs)
    for cid in (
        "r_phi_depresses_rejected",
        "r_phi_lifts_human",
        "r_phi_depresses_rejected_unfitted",
        "r_phi_lifts_human_unfitted",
    ):
        assert _claim(results, cid)["verdict"] == "holds", cid
    assert "on 5 of 5 seeds" in _claim(results, "r_phi_lifts_human")["evidence"]
    for r in recs:  # flip all: all claims fail
        for key in keys:
            s = r["reward_estimates"][key]
            s["spar_h_cp4"] = [-v for v in s["spar_h_cp4"]]
    results = _build(recs)
    assert _claim(results, "r_phi_lifts_human_unfitted")["verdict"] == "does not hold"
    report = render_report(results, {})
    assert "of 4 tested claims, 0 hold, 4 do not hold, 0 are inconclusive" in report


def test_report_notes_the_overseer_and_its_recorded_mistake_setting():
    results, _ = _results()
    report = render_report(results, {})
    assert "## Notes on choices the paper leaves open" in report
    assert "- a note" in report
    assert "near-perfect by default" in report and "`--overseer-mistake-rate`" in report
    assert "This run:" not in report  # a config without the mistake settings
    results["config"]["settings"] |= {"overseer_mistake_rate": 0.2, "overseer_mistake_kind": "miss"}
    report = render_report(results, {})
    assert "This run: mistake rate `0.2`, kind `miss`." in report
    assert "'overseer_mistake_rate': 0.2" in report  # the setup table shows the settings
