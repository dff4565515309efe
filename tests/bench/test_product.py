"""The product protocol: label cuts, a quick arm, its statistics, its verdicts, the sweep's
reserved seeds and the choice check (each check shown to fail on a bad input)."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from bench.paper.evaluations import AnalysisError
from bench.paper.product import (
    ProductSettings,
    cut_after_labels,
    product_frame,
    query_agreement,
    quick_product_settings,
    run_product_arm,
    run_product_ceilings,
    run_product_novice,
)
from bench.paper.product_analysis import (
    analyse_product,
    online_target,
    product_choice_check,
    rule_target,
)
from bench.paper.product_endings import WHERE, endings_table
from bench.paper.product_report import _ablations, _label_scaling, render_product
from bench.paper.product_sweep import (
    SweepSeedError,
    _seed_task,
    analyse,
    check_reserved,
    main,
    read_product_sweep,
    scaled_settings,
)
from bench.paper.protocol import collect_hitl, load_net, make_env, quick_settings
from bench.paper.solo_flights import evaluate_episodes_on_ic
from core.actions import ActionSwitches
from core.buffer import HitlBuffer, HitlStep
from core.end_reasons import EndReason
from core.learn.product_default import product_default, product_default_record

BUDGETS = (25, 150)


def _step(kind: str) -> HitlStep:
    obs = np.zeros(256, np.uint8)
    a, h = (1, 1, 0, 1), (1, 0, 1, 1)
    if kind == "i":
        return HitlStep(obs, a, h, h, intervened=True)
    if kind == "q":
        return HitlStep(obs, a, h, h, intervened=False, demonstrated=True, query_probability=0.1)
    return HitlStep(obs, a, None, a, intervened=False)


def test_cut_after_labels_keeps_exactly_n_labels_and_the_step_of_the_nth() -> None:
    buf = HitlBuffer([[_step(k) for k in "aqaia"], [_step(k) for k in "qaai"]])
    for n in (1, 2, 3, 4):
        cut = cut_after_labels(buf, n)
        assert cut.n_labels == n
        last = list(cut.steps())[-1]
        assert last.is_label  # cut right after the n-th label
    assert cut_after_labels(buf, 99).n_steps == buf.n_steps  # fewer labels: all of it


def test_a_quick_arm_flies_with_queries_and_holds_its_budgets() -> None:
    from core.model import novice

    novice_path = novice.novice_path()
    settings = replace(quick_settings(), online=None, eval_episodes=1, extra_eval_episodes=1)
    product = replace(quick_product_settings(), eval_episodes=2)  # its own, not settings'
    hitl = product_frame(190, settings, "conservative")
    arm = run_product_arm(hitl, novice_path, settings, product, "Q3")
    assert arm["method"] == product_default()[0].value
    assert sum(e["answered"] for e in arm["episodes"]) > 0  # it asked, the overseer answered
    for b in product.label_budgets:
        rec = arm["budgets"][str(b)]
        assert rec["labels"] <= b
        assert len(rec["final"]) == len(rec["heldout"]) == 5
    assert arm["budgets"][str(max(product.label_budgets))]["labels"] == max(product.label_budgets)
    # Each budget's label motions are those of the labels its checkpoint learned from.
    for rec in arm["budgets"].values():
        assert sum(rec["label_motions"].values()) == rec["labels"]
    for e in arm["episodes"]:
        share = e["query_agreement"]
        assert (share is None) == (e["answered"] == 0)
        assert share is None or 0.0 <= share <= 1.0
    nov = run_product_novice(hitl, novice_path, settings, product)
    assert len(nov["final"]) == len(nov["heldout"]) == 5
    # Every evaluation flight's ending is counted: 5 ICs x the product's 2 episodes.
    for rec in (*arm["budgets"].values(), nov):
        ends = rec["end_reasons"]
        assert sum(ends["final"].values()) == sum(ends["heldout"].values()) == 10
        assert set(ends["final"]) | set(ends["heldout"]) <= {r.value for r in EndReason}
    assert arm["eval_episodes"] == nov["eval_episodes"] == product.eval_episodes == 2
    # The novice's cell is the mean of the product's two episodes, not the settings' one.
    env = make_env(hitl.river_seed, settings)
    two = evaluate_episodes_on_ic(
        env, load_net(novice_path), hitl, 0, replace(settings, eval_episodes=2)
    )
    assert len(two) == 2 and nov["final"][0] == pytest.approx(float(np.mean(two)))


def test_the_product_evaluation_flies_its_own_episode_count() -> None:
    # Not the paper protocol's extra_eval_episodes: the product's own count, whatever the
    # protocol settings say, so every product cell (arm, novice, ceiling) shares it.
    from core.model import novice

    settings = replace(quick_settings(), online=None, eval_episodes=1, extra_eval_episodes=1)
    product = replace(quick_product_settings(), eval_episodes=3, label_budgets=(2,))
    assert product.evaluation(settings).eval_episodes == 3
    assert product.to_dict()["eval_episodes"] == 3
    hitl = collect_hitl(191, novice.novice_path(), settings, "conservative", record_labels=True)
    ceilings = run_product_ceilings(hitl, novice.novice_path(), settings, product)
    assert ceilings["eval_episodes"] == 3
    assert len(ceilings["2"]["heldout"]) == product.bc_draws


def _arm(scale: float, labels: int, rng: np.random.Generator) -> dict[str, Any]:
    return {
        "rule": "x",
        "method": "SPAR-Q",
        "episodes": [],
        "eval_episodes": 2,
        "budgets": {
            str(b): {
                "labels": min(b, labels),
                "final": list(scale * (10 + rng.random(5))),
                "heldout": list(scale * (10 + rng.random(5))),
            }
            for b in BUDGETS
        },
    }


def _records(default_scale: float, labels: int = 150) -> dict[str, list[dict[str, Any]]]:
    rng = np.random.default_rng(0)
    rule = str(product_default_record()["query_rule"])

    def rec(seed: int, arms: dict[str, float]) -> dict[str, Any]:
        return {
            "seed": seed,
            "novice": {
                "final": list(10 + rng.random(5)),
                "heldout": list(10 + rng.random(5)),
                "eval_episodes": 2,
            },
            "arms": {a: _arm(s, labels, rng) for a, s in arms.items()},
            "bc_random": None,
        }

    return {
        "reported": [rec(s, {"off": 1.5, "Q1": default_scale, "Q3": 2.0}) for s in range(5)],
        "further": [rec(s, {rule: default_scale}) for s in range(5, 10)],
    }


def _settings() -> dict[str, Any]:
    return {**ProductSettings().to_dict(), "label_budgets": list(BUDGETS)}


def test_the_evaluation_count_flown_is_checked_against_the_noise_records_choice() -> None:
    # The records flew 2 episodes per IC (``_records``).
    noise = {"seeds": [190, 191], "episodes": 6, "tolerance": 1.1, "components": {}, "table": {}}
    same = analyse_product(_records(3.0), _settings(), None, None, None, {**noise, "choice": 2})
    assert same["eval_noise"]["check"]["matches"] is True
    other = analyse_product(_records(3.0), _settings(), None, None, None, {**noise, "choice": 5})
    assert other["eval_noise"]["check"]["matches"] is False
    assert "eval_noise" not in analyse_product(_records(3.0), _settings(), None, None, None)


def test_a_group_that_would_mix_episode_counts_is_refused() -> None:
    good = analyse_product(_records(3.0), _settings(), None, None, None)
    assert good["further"]["episodes"] == 2
    mixed = _records(3.0)
    mixed["further"][2]["arms"][product_default_record()["query_rule"]]["eval_episodes"] = 1
    with pytest.raises(AnalysisError, match="mix evaluations of different episode counts"):
        analyse_product(mixed, _settings(), None, None, None)
    unrecorded = _records(3.0)
    del unrecorded["reported"][0]["novice"]["eval_episodes"]
    with pytest.raises(AnalysisError, match="seed 0 novice: None"):
        analyse_product(unrecorded, _settings(), None, None, None)


def test_the_ratio_target_holds_on_good_data_and_fails_on_bad() -> None:
    good = analyse_product(_records(3.0), _settings(), None, None, None)
    bad = analyse_product(_records(2.0), _settings(), None, None, None)
    over = analyse_product(_records(3.0, labels=151), _settings(), None, None, None)
    verdicts = [
        {a["criterion"][:40]: a["verdict"] for a in r["acceptance"][:2]} for r in (good, bad, over)
    ]
    assert set(verdicts[0].values()) == {"holds"}
    assert set(verdicts[1].values()) == {"does not hold"}  # 2x the novice: short of 2.5x
    # 151 labels at the 150 budget would break "<= 150 labels per seed".
    over_rec = _records(3.0, labels=151)
    for r in over_rec["further"]:
        for arm in r["arms"].values():
            arm["budgets"]["150"]["labels"] = 151
    over = analyse_product(over_rec, _settings(), None, None, None)
    assert {a["verdict"] for a in over["acceptance"][:2]} == {"does not hold"}
    rep = good["reported"]["arms"]["Q3"]["150"]["heldout"]
    assert rep["versus_Q1"]["mean"] < 0 and rep["versus_novice"]["ci95"][0] > 0
    text = render_product(good)
    assert "Held-out ICs first" in text and "**holds**" in text


def test_the_target_says_how_much_of_the_gap_to_the_overseer_it_asks_for() -> None:
    recs = _records(2.0)  # the novice ~10.5, the default ~21: 2x, short of 2.5x
    for r in recs["further"]:
        r["overseer_alone"] = {"final": [40.0] * 5, "heldout": [30.0] * 5}
    res = analyse_product(recs, _settings(), None, None, None)
    assert res["further"]["overseer_alone"]["heldout"]["mean"] == 30.0
    held = res["acceptance"][0]
    novice = res["further"]["novice"]["heldout"]["mean"]
    mine = res["further"]["arms"][product_default_record()["query_rule"]]["150"]["heldout"]
    assert held["overseer_alone"] == 30.0
    assert held["target_share_of_gap"] == pytest.approx(1.5 * novice / (30.0 - novice))
    assert held["share_of_gap"] == pytest.approx((mine["mean"] - novice) / (30.0 - novice))
    assert "of the novice-to-overseer gap" in held["evidence"]
    assert held["verdict"] == "does not hold"
    # Without the overseer's flights the evidence says nothing about a gap.
    plain = analyse_product(_records(2.0), _settings(), None, None, None)["acceptance"][0]
    assert "gap" not in plain["evidence"] and "share_of_gap" not in plain


def _online(rates: list[float], novice: list[float]) -> dict[str, Any]:
    return {
        "per_seed": [
            {
                "overseers": {
                    "conservative": {
                        "default_queries": {"last_two_sorties_rate": r},
                        "novice": {"last_two_sorties_rate": n},
                    }
                }
            }
            for r, n in zip(rates, novice, strict=True)
        ]
    }


def test_the_online_target_is_paired_and_fails_on_a_bad_arm() -> None:
    novice = [0.10, 0.12, 0.08, 0.11, 0.09]
    assert online_target(_online([0.02, 0.03, 0.01, 0.02, 0.02], novice))["verdict"] == "holds"
    assert (
        online_target(_online([0.09, 0.1, 0.07, 0.1, 0.08], novice))["verdict"] == "does not hold"
    )
    assert online_target(None)["verdict"] == "not run"


def test_the_online_target_says_when_no_learner_could_show_it() -> None:
    # Novice rates this uneven (the last run's: 10, 1, 1, 10 and 17 of 240 steps) leave
    # the paired interval above zero even for an arm that never needed the overseer.
    uneven = [n / 240 for n in (10, 1, 1, 10, 17)]
    perfect = online_target(_online([0.0] * 5, uneven))
    assert perfect["verdict"] == "does not hold"
    assert perfect["no_intervention_interval"]["ci95"][1] > 0
    assert "no learner can show the target" in perfect["evidence"]
    even = online_target(_online([0.0] * 5, [0.10, 0.12, 0.08, 0.11, 0.09]))
    assert even["verdict"] == "holds"
    assert "no learner" not in even["evidence"]


def test_the_sweep_refuses_reported_seeds() -> None:
    check_reserved([190, 199])
    with pytest.raises(SweepSeedError, match=r"reserved seeds 190\.\.199"):
        check_reserved([189, 190])
    assert main(["--seeds", "0-4"]) == 2
    assert main(["--seeds", "190-191", "--variants", "nonsense"]) == 2


def _sweep_records(q3_gain: float) -> list[dict[str, Any]]:
    rng = np.random.default_rng(1)
    out = []
    for s in range(190, 195):
        arms = {}
        for a, g in (("off", 0.0), ("Q1", 0.0), ("Q2", 0.0), ("Q3", q3_gain), ("Q1+focops", 0.0)):
            arms[a] = _arm(1.0, 150, rng)
            for b in arms[a]["budgets"].values():
                b["final"] = [v + g for v in b["final"]]
        out.append(
            {"seed": s, "novice": {"final": [10.0] * 5, "heldout": [10.0] * 5}, "arms": arms}
        )
    return out


def test_the_sweep_picks_a_rule_only_when_it_beats_q1_and_the_check_compares_constants() -> None:
    product = replace(ProductSettings(), label_budgets=BUDGETS)
    assert analyse(_sweep_records(0.0), product, ["focops"])["choice"]["query_rule"] == "Q1"
    won = analyse(_sweep_records(5.0), product, ["focops"])
    assert won["choice"]["query_rule"] == "Q3"
    assert won["table"]["Q3"]["150"]["versus_Q1"]["ci95"][0] > 0
    # The constants are checked against the record: a record that differs is caught.
    rec = analyse(_sweep_records(0.0), product, ["focops"])
    d = product_default_record()
    rec["choice"].update(query_rule=d["query_rule"], label_budget=d["label_budget"])
    rec["choice"]["min_gap"] = d["min_gap"]
    rec["choice"]["retrain"] = {
        k: product_default()[1].to_dict()[k] for k in rec["choice"]["retrain"]
    }
    assert product_choice_check(rec)["matches"]
    rec["choice"]["retrain"]["lr"] = 123.0
    assert not product_choice_check(rec)["matches"]
    rec["seeds"] = [0, 1]
    assert not product_choice_check(rec)["sweep_seeds_reserved"]
    assert product_choice_check(None)["matches"] is False
    # The rule target: Q1 as the default holds; another rule must beat Q1.
    assert rule_target(won)["verdict"] == "holds"


def test_the_report_lists_each_learner_variant_against_the_default() -> None:
    product = replace(ProductSettings(), label_budgets=BUDGETS)
    sweep = analyse(_sweep_records(0.0), product, ["focops"])
    lines = _ablations(sweep)
    row = sweep["table"]["Q1+focops"]["150"]["versus_Q1"]
    want = f"{row['mean']:+.2f} [{row['ci95'][0]:+.2f}, {row['ci95'][1]:+.2f}]"
    assert f"- adding SPAR-H's reward head and FOCOPS (`focops`): {want}" in lines
    assert not any("Q2" in line or "Q3" in line for line in lines)  # rules are not variants


def test_the_online_arm_with_queries_asks_and_retrains() -> None:
    from bench.paper.product_main import run_online_product
    from core.model import novice

    rec = run_online_product(0, novice.novice_path(), quick_settings())
    arms = rec["overseers"]["conservative"]
    assert set(arms) == {"novice", "default_queries"}
    asked = arms["default_queries"]
    assert sum(s["answered_queries"] for s in asked["sorties"]) > 0
    assert asked["retrains"] > 0 and arms["novice"]["retrains"] == 0
    assert 0.0 <= asked["last_two_sorties_rate"] <= 1.0


@pytest.mark.slow
def test_product_main_quick_writes_results_report_and_refuses_reserved_seeds(tmp_path) -> None:
    from bench.paper.product_main import main as product_main

    assert product_main(["--quick", "--seeds", "190-190", "--out", str(tmp_path)]) == 2
    code = product_main(
        ["--quick", "--seeds", "0-0", "--further-seeds", "1-1", "--out", str(tmp_path)]
    )
    assert code == 0
    res = json.loads((tmp_path / "product_results.json").read_text())
    assert res["default"]["method"] == "SPAR-Q"
    assert set(res["reported"]["arms"]) == {"off", "Q1", "Q2", "Q3"}
    assert res["reported"]["bc_random"]["3"]["heldout"]["draws"] == 3
    assert res["further"]["labels_per_seed"]
    assert len(res["acceptance"]) == 5
    assert "Product protocol" in (tmp_path / "product_report.md").read_text()


def test_the_rule_target_fails_when_a_non_control_default_does_not_beat_q1(monkeypatch) -> None:
    import bench.paper.product_analysis as pa

    product = replace(ProductSettings(), label_budgets=BUDGETS)
    tie = analyse(_sweep_records(0.0), product, ["focops"])
    won = analyse(_sweep_records(5.0), product, ["focops"])
    monkeypatch.setattr(pa, "product_default_record", lambda: {"query_rule": "Q3"})
    assert pa.rule_target(tie)["verdict"] == "does not hold"
    assert pa.rule_target(won)["verdict"] == "holds"
    assert pa.rule_target(None)["verdict"] == "does not hold"


def _with_scaled_budget(records: list[dict[str, Any]], gain: float) -> list[dict[str, Any]]:
    rng = np.random.default_rng(2)
    for r in records:
        top = r["arms"]["Q1"]["budgets"]["150"]
        r["arms"]["Q1"]["budgets"]["300"] = {
            "labels": 300,
            "final": [v + gain + rng.random() for v in top["final"]],
            "heldout": [v + gain + rng.random() for v in top["heldout"]],
        }
    return records


def test_label_scaling_says_whether_more_labels_help_and_can_say_no() -> None:
    product = replace(ProductSettings(), label_budgets=BUDGETS)
    assert analyse(_sweep_records(0.0), product, ["focops"])["label_scaling"] is None
    flat = analyse(_with_scaled_budget(_sweep_records(0.0), -0.5), product, ["focops"])
    more = analyse(_with_scaled_budget(_sweep_records(0.0), 5.0), product, ["focops"])
    assert flat["label_scaling"]["budget"] == 300
    assert (
        flat["label_scaling"]["versus_base"]["ci95"][0]
        < 0
        < flat["label_scaling"]["versus_base"]["ci95"][1]
    )
    assert more["label_scaling"]["versus_base"]["ci95"][0] > 0
    assert "do not measurably help" in _label_scaling(flat["label_scaling"])[-1]
    assert "more labels help" in _label_scaling(more["label_scaling"])[-1]
    # The ratio target carries it into its evidence.
    res = analyse_product(_records(2.0), _settings(), None, None, flat)
    first = res["acceptance"][0]
    assert "300 labels instead of 150" in first["evidence"]
    assert first["label_scaling"] == flat["label_scaling"]["versus_base"]


def test_the_sweeps_control_flies_on_to_the_scaled_budget_without_changing_the_others() -> None:
    from core.model import novice

    settings = replace(quick_settings(), online=None)
    product = quick_product_settings()
    hitl = product_frame(190, settings, "conservative")
    plain = run_product_arm(hitl, novice.novice_path(), settings, product, "Q1")
    scaled = _seed_task(190, novice.novice_path(), settings, product, [("Q1", "default")])
    arm = scaled["arms"]["Q1"]["budgets"]
    top = max(product.label_budgets)
    assert scaled_settings(product).label_budgets == (*product.label_budgets, 2 * top)
    assert arm[str(2 * top)]["labels"] > top
    for b in product.label_budgets:
        assert arm[str(b)] == plain["budgets"][str(b)]


def test_query_agreement_compares_the_motion_flown_not_the_raw_action() -> None:
    obs = np.zeros(256, np.uint8)
    fwd, fwd_lat, up = (1, 1, 0, 1), (1, 1, 0, 2), (2, 1, 1, 1)  # longitudinal 0 = forward

    def asked(proposal: tuple[int, int, int, int], shown: tuple[int, int, int, int]) -> HitlStep:
        return HitlStep(obs, proposal, shown, shown, intervened=False, demonstrated=True)

    switches = ActionSwitches()
    # Forward with a lateral choice behind it still flies forward: the same motion.
    assert query_agreement([asked(fwd_lat, fwd)], switches) == 1.0
    assert query_agreement([asked(up, fwd), asked(fwd, fwd), _step("a")], switches) == 0.5
    assert query_agreement([_step("a"), _step("i")], switches) is None


def test_the_report_says_how_often_the_policy_already_did_what_it_was_shown() -> None:
    recs = _records(3.0)
    for r in recs["further"]:
        for arm in r["arms"].values():
            arm["episodes"] = [
                {"query_agreement": None},
                {"query_agreement": 0.4},
                {"query_agreement": 0.8},
            ]
    view = analyse_product(recs, _settings(), None, None, None)["further"]
    rule = str(product_default_record()["query_rule"])
    a = view["query_agreement"][rule]
    assert a["first"] == pytest.approx(0.4) and a["last"] == pytest.approx(0.8)
    text = render_product(analyse_product(recs, _settings(), None, None, None))
    assert "40 % in the first HITL episode that asked, 80 % in the last" in text
    # Records without it (older runs, arms that never asked) show no such line.
    assert (
        "query_agreement"
        not in analyse_product(_records(3.0), _settings(), None, None, None)["further"]
    )


def test_a_report_rendered_elsewhere_still_finds_the_committed_product_sweep(tmp_path) -> None:
    committed = read_product_sweep(tmp_path)  # nothing in tmp_path: the committed record
    assert committed is not None and committed["seeds"] == list(range(190, 200))
    (tmp_path / "product_sweep.json").write_text(json.dumps({"seeds": [190]}))
    assert read_product_sweep(tmp_path) == {"seeds": [190]}  # the out directory's own first


def _with_endings(
    recs: dict[str, list[dict[str, Any]]], held: dict[str, int], train: dict[str, int]
) -> None:
    """Give every record end counts: the default's at its budget as given (``held`` on
    held-out ICs, ``train`` on training ICs), every other budget ending otherwise, the
    novice and the overseer alone fixed (10 episodes per IC set each). The further seeds
    carry the overseer's flights themselves; the reported seeds' come from the paper
    protocol's ceilings (``main_records``), as in a full run."""
    rule = str(product_default_record()["query_rule"])
    top = str(product_default_record()["label_budget"])
    for group in ("further", "reported"):
        for r in recs[group]:
            for b, cell in r["arms"][rule]["budgets"].items():
                cell["end_reasons"] = (
                    {"final": dict(train), "heldout": dict(held)}
                    if b == top
                    else {w: {"Collision": 10} for w in WHERE}
                )
                motions = {"longitudinal forward": 3, "yaw left": 1}
                cell["label_motions"] = motions if b == top else {"vertical up": 9}
            r["novice"]["end_reasons"] = {w: {"OutOfVolumeHorizontal": 10} for w in WHERE}
    alone = {
        "final": [40.0] * 5,
        "heldout": [30.0] * 5,
        "end_reasons": {w: {"Success": 7, "MaxStepReached": 3} for w in WHERE},
    }
    for r in recs["further"]:
        r["overseer_alone"] = alone


def _main_records(seeds: range, alone: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    return {"conservative": [{"seed": s, "ceilings": {"overseer_alone": alone}} for s in seeds]}


def test_the_endings_name_where_the_default_fails_beyond_the_overseer() -> None:
    recs = _records(2.0)
    _with_endings(
        recs,
        held={"OutOfVolumeVertical": 4, "Success": 5, "Idle": 1},
        train={"YawOverDeviation": 2, "Success": 8},
    )
    reported_alone = {
        "final": [40.0] * 5,
        "heldout": [30.0] * 5,
        "end_reasons": {"final": {"Success": 10}, "heldout": {"Idle": 10}},
    }
    main = _main_records(range(5), reported_alone)
    res = analyse_product(recs, _settings(), main, None, None)
    view = res["further"]["endings"]
    held, train = view["heldout"], view["final"]
    assert held["default"]["episodes"] == 50 and held["overseer_alone"]["episodes"] == 50
    # The default's cells are its checkpoint's at the default budget, not another budget's.
    assert held["default"]["share"] == pytest.approx(
        {"OutOfVolumeVertical": 0.4, "Success": 0.5, "Idle": 0.1}
    )
    assert train["default"]["share"] == pytest.approx({"YawOverDeviation": 0.2, "Success": 0.8})
    assert held["novice"]["share"] == {"OutOfVolumeHorizontal": 1.0}
    assert held["largest_excess"] == {
        "reason": "OutOfVolumeVertical",
        "default": 0.4,
        "overseer_alone": 0.0,
    }
    assert train["largest_excess"]["reason"] == "YawOverDeviation"
    assert view["label_motions"] == {
        "labels": 20,
        "share": {"longitudinal forward": 0.75, "yaw left": 0.25},
    }
    text = render_product(res)
    assert "How the evaluation flights end" in text
    # Columns: default, novice, overseer on held-out ICs, then the same on training ICs.
    assert "| OutOfVolumeVertical | 40 % | 0 % | 0 % | 0 % | 0 % | 0 % |" in text
    assert "| YawOverDeviation | 0 % | 0 % | 0 % | 20 % | 0 % | 0 % |" in text
    assert "is **OutOfVolumeVertical**, 40 % of its episodes against 0 %" in text
    assert "the 20 labels these checkpoints learned from (pooled over the seeds): " in text
    assert "longitudinal forward 75 %; yaw left 25 %" in text
    # The reported seeds' overseer flights come from the paper protocol's ceilings: there
    # the overseer idles on every held-out IC, so Idle is no excess for the default.
    rep = res["reported"]["endings"]
    assert rep["heldout"]["overseer_alone"]["share"] == {"Idle": 1.0}
    assert rep["heldout"]["largest_excess"]["reason"] == "OutOfVolumeVertical"
    # Without counts (a run from before they were kept): no table, a note, nothing breaks.
    old = analyse_product(_records(2.0), _settings(), None, None, None)
    assert "endings" not in old["further"]
    assert "do not say how the flights ended" in render_product(old)


def test_the_endings_say_so_when_the_default_fails_no_more_than_the_overseer() -> None:
    # The check must be able to come out empty: the default ending like the overseer, and
    # a default succeeding more often than the overseer is no failure to name.
    recs = _records(2.0)
    _with_endings(recs, held={"Success": 7, "MaxStepReached": 3}, train={"Success": 10})
    view = analyse_product(recs, _settings(), None, None, None)["further"]["endings"]
    assert view["heldout"]["largest_excess"] is None and view["final"]["largest_excess"] is None
    text = "\n".join(endings_table(view))
    assert text.count("no failure ending is more common for the default") == 2
