"""bench.paper.motion_recall: which of the overseer's motions a policy flies on its own."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from bench.paper.motion_recall import (
    FORWARD,
    LAST_STEPS,
    MOTION_RECALL_FILE,
    OverseerWatch,
    main,
    read_motion_recall,
    recall,
    recall_section,
    recall_summary,
    recall_table,
    recall_view,
    tally_flight,
    watched_flights,
)
from bench.paper.product import ProductSettings, product_frame
from bench.paper.product_analysis import analyse_product
from bench.paper.product_endings import NOT_FAILURES
from bench.paper.product_report import render_product
from bench.paper.protocol import load_net, make_env, quick_settings
from bench.paper.results_files import PAPER_RESULTS
from bench.paper.solo_flights import EndTally, evaluate_episodes_on_ic, evaluate_heldout_episodes
from core.actions import describe_action, effective_action
from core.end_reasons import EndReason
from core.learn.product_default import product_default_record
from core.model import novice as shipped
from core.runner import fly_episode, sim_rig

YAW_LEFT = "yaw left"
LATERAL_LEFT = "lateral left"


def test_recall_counts_the_steps_the_policy_flew_the_overseers_motion() -> None:
    confusion = {
        FORWARD: {FORWARD: 9, YAW_LEFT: 1},
        YAW_LEFT: {YAW_LEFT: 1, FORWARD: 3},
        LATERAL_LEFT: {FORWARD: 2},
    }
    r = recall(confusion)
    assert r[FORWARD] == {"steps": 10, "flown": 9, "share": 0.9}
    assert r[YAW_LEFT]["share"] == pytest.approx(0.25)
    assert r[LATERAL_LEFT] == {"steps": 2, "flown": 0, "share": 0.0}
    # Corrections pool every motion but forward: 1 flown of 6.
    assert r["correction"] == {"steps": 6, "flown": 1, "share": pytest.approx(1 / 6)}
    # A policy that never met a correction has no correction recall (not 0 %).
    assert recall({FORWARD: {FORWARD: 3}})["correction"]["share"] is None


def _flights(correct: int, missed: int, forward: int = 20) -> dict[str, Any]:
    conf = {FORWARD: {FORWARD: forward}}
    if correct or missed:
        conf[YAW_LEFT] = {k: v for k, v in ((YAW_LEFT, correct), (FORWARD, missed)) if v}
    return {"confusion": conf, "before_failure": {YAW_LEFT: {FORWARD: 2}}, "ends": {}}


def _record(default: tuple[int, int], novice: tuple[int, int]) -> dict[str, Any]:
    return {
        "default": {w: _flights(*default) for w in ("heldout", "final")},
        "novice": {w: _flights(*novice) for w in ("heldout", "final")},
    }


def test_the_view_pools_steps_and_pairs_the_seeds_correction_recall() -> None:
    recs = [_record((1, 3), (2, 2)), _record((0, 4), (1, 3)), _record((3, 1), (1, 3))]
    view = recall_view(recs)["heldout"]
    assert view["default"]["recall"]["correction"] == {"steps": 12, "flown": 4, "share": 4 / 12}
    assert view["default"]["steps"] == 3 * 24
    assert view["correction_per_seed"]["default"] == [0.25, 0.0, 0.75]
    assert view["correction_per_seed"]["novice"] == [0.5, 0.25, 0.25]
    d = view["default_minus_novice"]
    assert d["n"] == 3 and d["mean"] == pytest.approx(0.0)
    assert view["default"]["before_failure"]["correction"] == {"steps": 6, "flown": 0, "share": 0}
    # A seed on which one policy met no correction is left out of the pairing; with
    # fewer than two pairs left there is no interval.
    sparse = recall_view([_record((1, 3), (0, 0)), _record((0, 4), (1, 3))])["final"]
    assert sparse["correction_per_seed"]["novice"][0] is None
    assert sparse["default_minus_novice"] is None


def test_the_table_shows_a_share_with_its_steps_and_a_dash_where_none_was_met() -> None:
    view = recall_view([_record((1, 3), (0, 0)), _record((0, 4), (1, 3))])
    text = "\n".join(recall_table(view))
    assert "| longitudinal forward | 100 % (40) | 100 % (40) |" in text
    assert f"| {YAW_LEFT} | 12 % (8) | 25 % (4) |" in text
    assert (
        f"any but forward, last {LAST_STEPS} steps before a failure | 0 % (4) | 0 % (4) |" in text
    )
    assert "held-out ICs" in text.split("training ICs")[0]
    # The pairing needs two seeds that both met a correction: here there is one.
    assert "paired t" not in text


def test_watching_a_flight_does_not_change_it() -> None:
    # The overseer's search restores the simulator: a watched flight is the evaluation's.
    settings = replace(quick_settings(), online=None, eval_episodes=2)
    hitl = product_frame(190, settings, "conservative")
    net = load_net(shipped.novice_path())
    env = make_env(hitl.river_seed, settings)
    ends: EndTally = Counter()
    plain = [
        r
        for i in range(len(hitl.ics))
        for r in evaluate_episodes_on_ic(env, net, hitl, i, settings, ends)
    ]
    watched = watched_flights(net, hitl, settings, 2, "final")
    assert [f["reward"] for f in watched["flights"]] == plain
    assert watched["ends"] == dict(ends)
    held = [r for ic in evaluate_heldout_episodes(net, hitl, settings) for r in ic]
    held_watched = watched_flights(net, hitl, settings, 2, "heldout")
    assert [f["reward"] for f in held_watched["flights"]] == held
    # Every step is counted once; the last steps of each failed flight once more.
    steps = sum(n for row in watched["confusion"].values() for n in row.values())
    assert steps == sum(f["steps"] for f in watched["flights"]) > 0
    failed = [f for f in watched["flights"] if f["end"] not in NOT_FAILURES]
    last = sum(n for row in watched["before_failure"].values() for n in row.values())
    assert last == sum(min(LAST_STEPS, f["steps"]) for f in failed)


class _AlwaysYawLeft:
    """An overseer whose best action is always the same: the watch must record it as the
    overseer's side and the policy's proposal as the other."""

    action = (1, 0, 1, 1)

    def best_action(self, env: object) -> tuple[int, int, int, int]:
        return self.action


def test_the_watch_records_the_overseers_motion_then_the_policys() -> None:
    settings = replace(quick_settings(), online=None)
    hitl = product_frame(190, settings, "conservative")
    net = load_net(shipped.novice_path())
    env = make_env(hitl.river_seed, settings)
    sw = env.config.switches
    watch = OverseerWatch(_AlwaysYawLeft(), env)  # type: ignore[arg-type]
    flown = fly_episode(sim_rig(env, watch, ic_seed=hitl.ic_seeds[0]), net, seed=3)
    name = describe_action(effective_action(_AlwaysYawLeft.action, sw))
    assert name == YAW_LEFT
    assert {b for b, _ in watch.pairs} == {name}
    proposed = [describe_action(effective_action(s.agent_action, sw)) for s in flown.history]
    assert [p for _, p in watch.pairs] == proposed


def test_a_flights_last_steps_count_only_when_it_failed() -> None:
    pairs = [(FORWARD, FORWARD)] * 10 + [(YAW_LEFT, FORWARD)] * LAST_STEPS
    every: Counter[tuple[str, str]] = Counter()
    last: Counter[tuple[str, str]] = Counter()
    tally_flight(pairs, EndReason.OUT_OF_VOLUME_HORIZONTAL.value, every, last)
    assert every == Counter({(FORWARD, FORWARD): 10, (YAW_LEFT, FORWARD): LAST_STEPS})
    assert last == Counter({(YAW_LEFT, FORWARD): LAST_STEPS})  # the last steps, not the first
    for ok in (EndReason.SUCCESS, EndReason.MAX_STEP_REACHED):
        kept: Counter[tuple[str, str]] = Counter()
        tally_flight(pairs, ok.value, Counter(), kept)
        assert not kept
    short: Counter[tuple[str, str]] = Counter()
    tally_flight(pairs[:3], EndReason.COLLISION.value, Counter(), short)
    assert sum(short.values()) == 3


def test_the_cli_refuses_bad_input_with_a_reason(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--seeds", "3-4", "--quick"]) == 2
    assert "reserved seeds 190..199 only" in capsys.readouterr().err
    assert main(["--seeds", "190-191", "--episodes", "0", "--quick"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["--seeds", "one", "--quick"]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["--seeds", "190-191", "--workers", "0", "--quick"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err


def test_a_quick_run_writes_the_record(tmp_path: Path) -> None:
    assert main(["--seeds", "190-191", "--quick", "--workers", "1", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / MOTION_RECALL_FILE).read_text())
    assert record["quick"] and record["seeds"] == [190, 191]
    assert [r["seed"] for r in record["records"]] == [190, 191]
    assert record["view"] == recall_view(record["records"])


def _record_file(default: dict[str, object] | None, quick: bool = False) -> dict[str, Any]:
    # Default corrections 3/4, 2/4, 4/4 per seed; the novice's 1/4, 0/4, 1/4.
    recs = [_record((3, 1), (1, 3)), _record((2, 2), (0, 4)), _record((4, 0), (1, 3))]
    return {
        "seeds": [190, 191, 192],
        "episodes": 1,
        "quick": quick,
        "last_steps": LAST_STEPS,
        "default": default,
        "view": recall_view(recs),
        "records": recs,
    }


def test_the_report_says_whether_the_record_flew_this_codes_default() -> None:
    good = recall_summary(_record_file(product_default_record()))
    assert good["matches"] is True and "records" not in good
    text = "\n".join(recall_section(good))
    assert "reserved seeds [190, 191, 192]" in text
    assert "flown with the product default of this code." in text
    # Held-out: forward 60 of 60 each; other motions 9 of 12 (novice 2 of 12); before a
    # failure 0 of 6. Per seed 0.5, 0.5, 0.75 more: mean 58.3 points, sd 14.4,
    # t(2) 4.303 -> [22.5, 94.2]. The sign says default minus novice.
    assert "flies forward on 100 % of the steps where that is the overseer's best" in text
    assert "other motions on 75 % (the novice 17 %; default minus novice per seed" in text
    assert "+58.3 points [+22.5, +94.2], paired t)" in text
    assert f"on 0 % (the novice 0 %) in the last {LAST_STEPS} steps before a failure" in text
    assert "Any motion but forward, default minus novice over 3 seeds (paired t): +58.3" in text
    # A record flown with other constants is named as such, not passed off as the default's.
    other = {**product_default_record(), "query_rule": "Q2"}
    stale = "\n".join(recall_section(recall_summary(_record_file(other))))
    assert "**another learner than this code's product default**" in stale
    quick = recall_summary(_record_file(product_default_record(), quick=True))
    assert quick["matches"] is False
    assert "**the quick smoke-test settings" in "\n".join(recall_section(quick))
    assert recall_summary(_record_file(None))["matches"] is False
    assert recall_section(None) == []


def test_the_product_analysis_carries_the_record_into_the_report() -> None:
    product = analyse_product({}, ProductSettings().to_dict(), None, None, None, None, None)
    assert "motion_recall" not in product
    assert "Which motions the default flies" not in render_product(product)
    with_recall = analyse_product(
        {},
        ProductSettings().to_dict(),
        None,
        None,
        None,
        None,
        _record_file(product_default_record()),
    )
    assert with_recall["motion_recall"]["matches"] is True
    assert "### Which motions the default flies" in render_product(with_recall)


def test_the_committed_record_is_the_product_defaults_on_reserved_seeds() -> None:
    record = read_motion_recall(PAPER_RESULTS)
    assert record is not None, f"{MOTION_RECALL_FILE} is committed beside the other records"
    assert not record["quick"]
    assert all(190 <= s <= 199 for s in record["seeds"])  # a diagnostic for choosing only
    assert record["default"] == product_default_record()
    assert record["view"] == recall_view(record["records"])
