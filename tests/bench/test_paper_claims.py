"""bench.paper.claims: the claim tables, judged on synthetic seed records."""

from __future__ import annotations

from bench.paper.claims import RANKING_CLAIMS, REWARD_CLAIMS, claims, reward_claims
from bench.paper.evaluations import final, per_checkpoint
from tests.bench.paper_fakes import fake_record


def _ranking_claims(methods: list[str], means: dict[str, float] | None = None):
    recs = [fake_record(s, methods, means) for s in range(3)]
    return claims(final(recs, methods), per_checkpoint(recs, methods), methods)


def test_every_ranking_row_gives_one_claim_in_table_order():
    out = _ranking_claims(["SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR"])
    assert [c["id"] for c in out] == [row.id for row in RANKING_CLAIMS]
    assert [c["claim"] for c in out] == [row.claim for row in RANKING_CLAIMS]
    assert all(c["group"] == "issue" and c["verdict"] != "not tested" for c in out)


def test_an_untested_claim_says_which_methods_it_needs():
    # SPAR-D is SPAR-H's rival, but without SPAR-P the SPAR-D claim has nothing to compare.
    by_id = {c["id"]: c for c in _ranking_claims(["SPAR-H", "SPAR-D"])}
    assert by_id["spar_h_highest_mean"]["verdict"] != "not tested"
    assert "best other SPAR-D" in by_id["spar_h_highest_mean"]["evidence"]
    assert by_id["spar_d_below_spar_p"]["verdict"] == "not tested"
    assert by_id["spar_d_below_spar_p"]["evidence"] == "needs SPAR-D and SPAR-P"
    assert by_id["spar_d_below_spar_p"]["holds"] is None
    alone = {c["id"]: c for c in _ranking_claims(["SPAR-H"])}
    assert alone["spar_h_lowest_std"]["evidence"] == "needs SPAR-H and at least one other method"
    assert alone["spar_r_flat"]["evidence"] == "needs SPAR-R"


def test_methods_outside_the_paper_are_no_rivals():
    # SPAR-HA (the product default) is not in the paper: SPAR-P beside it ranks nothing.
    by_id = {c["id"]: c for c in _ranking_claims(["SPAR-P", "SPAR-HA"])}
    assert by_id["spar_p_second"]["verdict"] == "not tested"
    assert by_id["spar_p_second"]["evidence"] == "needs SPAR-P and at least one other method"


def test_reward_claims_without_estimates_are_not_tested():
    out = reward_claims(None)
    assert [c["id"] for c in out] == [row.id for row in REWARD_CLAIMS]
    assert all(c["verdict"] == "not tested" and c["group"] == "reward_estimator" for c in out)
