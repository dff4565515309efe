"""bench.paper.analysis, report and figures on synthetic seed records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.paper.analysis import AnalysisError, build_results
from bench.paper.figures import write_figures
from bench.paper.report import render_report
from tests.bench.paper_fakes import ALL_METHODS, fake_config, fake_record


def _claim(results, cid):
    return next(c for c in results["claims"] if c["id"] == cid)


def _results(final_means=None, spread=None, methods=ALL_METHODS, n_seeds=3):
    recs = [fake_record(s, methods, final_means, spread) for s in range(n_seeds)]
    return build_results(recs, methods, fake_config()), recs


def test_final_stats_are_computed_from_the_per_seed_rewards():
    results, recs = _results()
    f = results["final"]["IWR"]
    rewards = np.array([r["methods"]["IWR"]["final"] for r in recs])
    assert f["mean"] == pytest.approx(rewards.mean())
    assert f["std"] == pytest.approx(np.mean([np.std(r, ddof=1) for r in rewards]))
    assert f["std_across_seeds"] == pytest.approx(np.std(rewards.mean(1), ddof=1))
    lo, hi = f["ci95"]
    assert lo <= f["mean"] <= hi
    novice = np.array([r["novice"] for r in recs])
    assert results["per_checkpoint"]["novice"]["mean"] == pytest.approx(novice.mean(0).tolist())


def test_claims_hold_when_the_numbers_say_so():
    means = {"SPAR-H": 30, "SPAR-P": 25, "IWR": 20, "HG-DAgger": 18, "COACH": 15}
    means |= {"SPAR-D": 12, "SPAR-R": 10}
    spread = {m: 3.0 for m in ALL_METHODS} | {"SPAR-H": 0.5}
    results, _ = _results(means, spread)
    assert results["ranking"][:2] == ["SPAR-H", "SPAR-P"]
    assert _claim(results, "spar_h_highest_mean")["holds"] is True
    assert _claim(results, "spar_h_lowest_std")["holds"] is True
    assert _claim(results, "spar_p_second")["holds"] is True
    assert _claim(results, "spar_d_below_spar_p")["holds"] is True


def test_claims_fail_when_the_numbers_say_so():
    means = {"SPAR-H": 10, "SPAR-P": 12, "SPAR-D": 40, "IWR": 20}
    spread = {m: 1.0 for m in ALL_METHODS} | {"SPAR-H": 6.0}
    results, _ = _results(means, spread)
    assert _claim(results, "spar_h_highest_mean")["holds"] is False
    assert _claim(results, "spar_h_lowest_std")["holds"] is False
    assert _claim(results, "spar_p_second")["holds"] is False
    assert _claim(results, "spar_d_below_spar_p")["holds"] is False
    assert "SPAR-D" in _claim(results, "spar_h_highest_mean")["evidence"]


def test_spar_r_flat_follows_the_gain_interval():
    recs = [fake_record(s, ALL_METHODS) for s in range(3)]
    for r in recs:  # SPAR-R exactly the novice: zero gain, flat
        r["methods"]["SPAR-R"]["per_checkpoint"] = list(r["novice"])
    assert _claim(build_results(recs, ALL_METHODS, fake_config()), "spar_r_flat")["holds"]
    for r in recs:  # a large, consistent gain: not flat
        r["methods"]["SPAR-R"]["per_checkpoint"] = [v + 20 for v in r["novice"]]
    assert not _claim(build_results(recs, ALL_METHODS, fake_config()), "spar_r_flat")["holds"]


def test_claims_about_methods_not_run_are_not_tested():
    results, _ = _results(methods=["IWR", "COACH"])
    assert all(c["holds"] is None for c in results["claims"])
    assert results["reward_estimates"] is None


def test_records_missing_a_method_are_refused():
    recs = [fake_record(0, ["IWR"])]
    with pytest.raises(AnalysisError, match="COACH"):
        build_results(recs, ["IWR", "COACH"], fake_config())


def test_results_are_json_and_report_shows_the_tables(tmp_path):
    results, _ = _results()
    text = json.dumps(results, sort_keys=True)
    assert json.loads(text) == json.loads(json.dumps(results, sort_keys=True))
    figures = write_figures(results, tmp_path)
    for name in figures.values():
        assert (tmp_path / name).stat().st_size > 1000
    assert set(figures) == {
        "per_checkpoint",
        "final",
        "reward_ep0_agent",
        "reward_ep4_executed",
        "online_rate",
        "online_trajectory",
    }
    report = render_report(results, figures)
    assert "846" in report and "17.02 %" in report  # the paper's table beside ours
    for m in ALL_METHODS:
        assert f"| {m} |" in report
    assert "Do the paper's claims hold here?" in report
    t1 = results["table1"]["first_seed"]["overall"]
    assert f"**{t1['steps']}**" in report
    for name in figures.values():
        assert f"]({name})" in report
    best = results["ranking"][0]
    assert f"{results['final'][best]['mean']:.2f}" in report


def test_reward_estimate_margins():
    results, recs = _results()
    s = recs[0]["reward_estimates"]["episode0_agent"]
    m = results["reward_estimates"]["episode0_agent"]["margins"]["spar_h_cp4"]
    r, mask = np.array(s["spar_h_cp4"]), np.array(s["intervened"])
    assert m["difference"] == pytest.approx(r[mask].mean() - r[~mask].mean())


def test_online_moving_average_and_second_half():
    results, recs = _results()
    onl = results["online"]["per_seed"][0]["spar_h"]
    flags = [f for s in recs[0]["online"]["spar_h"]["sorties"] for f in s["intervened"]]
    assert len(onl["moving_average"]) == len(flags)
    assert onl["moving_average"][-1] == pytest.approx(np.mean(flags[-10:]))
    half = len(flags) // 2
    assert onl["second_half_moving_average_mean"] == pytest.approx(
        np.mean(onl["moving_average"][half:])
    )


def test_reward_estimator_claims_follow_the_margins():
    recs = [fake_record(s, ALL_METHODS) for s in range(3)]
    for r in recs:
        for key, cp4_at_interventions in (("episode0_agent", -1.0), ("episode4_executed", 1.0)):
            s = r["reward_estimates"][key]
            mask = np.array(s["intervened"])
            s["novice"] = [0.0] * len(mask)
            s["spar_h_cp4"] = np.where(mask, cp4_at_interventions, 0.0).tolist()
    results = build_results(recs, ALL_METHODS, fake_config())
    assert _claim(results, "r_phi_depresses_rejected")["holds"] is True
    assert _claim(results, "r_phi_lifts_human")["holds"] is True
    assert "on 3 of 3 seeds" in _claim(results, "r_phi_lifts_human")["evidence"]
    for r in recs:  # flip both: both claims fail
        for key in ("episode0_agent", "episode4_executed"):
            s = r["reward_estimates"][key]
            s["spar_h_cp4"] = [-v for v in s["spar_h_cp4"]]
    results = build_results(recs, ALL_METHODS, fake_config())
    assert _claim(results, "r_phi_depresses_rejected")["holds"] is False
    assert _claim(results, "r_phi_lifts_human")["holds"] is False
    report = render_report(results, {})
    assert "0 of 2 tested claims hold" in report


def test_report_notes_the_overseer_and_its_recorded_mistake_setting():
    results, _ = _results()
    report = render_report(results, {})
    assert "## Notes on choices the paper leaves open" in report
    assert "- a note" in report
    assert "near-perfect by default" in report and "`--overseer-mistake-rate`" in report
    assert "This run:" not in report  # a config without the settings: no claim about them
    results["config"]["settings"] = {"overseer_mistake_rate": 0.2, "overseer_mistake_kind": "miss"}
    report = render_report(results, {})
    assert "This run: mistake rate `0.2`, kind `miss`." in report
    assert "'overseer_mistake_rate': 0.2" in report  # the setup table shows the settings
