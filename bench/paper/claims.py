"""The judged statements of the report: the paper's claims and issue 9's acceptance targets.

Each paper claim is one small function from the analysed numbers to a verdict and the
evidence behind it; a table of claims drives them (``RANKING_CLAIMS`` for the final
ranking, ``REWARD_CLAIMS`` for the reward estimator), so a claim is added by writing its
function and one table row. A verdict is holds / does not hold / inconclusive (the paired
t CI95 of the per-seed difference spans zero) / not tested (a method the claim names was
not run); ``holds`` is True / False / None accordingly. Every interval is a paired t
interval over seeds (``bench.paper.stats``), the acceptance targets' too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from bench.paper.evaluations import NOVICE, PAPER_METHODS, paired, ranking
from bench.paper.stats import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    NOT_TESTED,
    Summary,
    Verdict,
    direction_verdict,
    paired_t_interval,
    within_verdict,
)

TARGET_RATIO = 2.5  # issue 9: the product default's final mean >= 2.5x the novice's
TARGET_INTERVENTIONS = 150  # ... using at most this many interventions per seed
ONLINE_TARGET_FRACTION = 0.5  # online: last two sorties' rate <= half the no-learning arm's


def _fmt(x: float) -> str:
    return f"{x:.2f}"


def _show(d: Summary) -> str:
    return f"{_fmt(d.mean)} (t CI95 [{_fmt(d.ci95[0])}, {_fmt(d.ci95[1])}])"


def _verdict_fields(c: dict[str, Any], verdict: Verdict) -> None:
    c["verdict"] = verdict
    c["holds"] = {HOLDS: True, FAILS: False}.get(verdict)


# ---------------------------------------------------------------- the final ranking


@dataclass(frozen=True)
class Ranking:
    """What the ranking claims read: one overseer model's final and per-checkpoint
    statistics, and the paper's methods that ran, in the order they ran."""

    final: Mapping[str, Any]
    per_checkpoint: Mapping[str, Any]
    paper: list[str]

    def mean(self, method: str) -> float:
        """The method's final mean."""
        return float(self.final[method]["mean"])

    def rivals(self, target: str) -> list[str]:
        """The paper's methods that ran, ``target`` left out."""
        return [m for m in self.paper if m != target]

    def diff(self, a: str, b: str) -> Summary:
        """Paired per-seed difference of final means, a minus b."""
        return paired(self.final[a], self.final[b], "claim", a, b)


def spar_h_highest_mean(r: Ranking) -> tuple[Verdict, str]:
    """SPAR-H's final mean above the best other method's."""
    best = max(r.rivals("SPAR-H"), key=r.mean)
    d = r.diff("SPAR-H", best)
    return direction_verdict(d), (
        f"SPAR-H {_fmt(r.mean('SPAR-H'))} vs best other {best} {_fmt(r.mean(best))}; "
        f"paired per-seed difference {_show(d)}"
    )


def spar_h_lowest_std(r: Ranking) -> tuple[Verdict, str]:
    """SPAR-H's std (the paper's error bar: spread over the five ICs) below the lowest
    other method's."""
    std = {m: r.final[m]["std"] for m in r.paper}
    low = min(r.rivals("SPAR-H"), key=lambda m: std[m])
    d = paired_t_interval(r.final[low]["per_seed_std"], r.final["SPAR-H"]["per_seed_std"])
    return direction_verdict(d), (
        f"SPAR-H std {_fmt(std['SPAR-H'])} vs lowest other {low} {_fmt(std[low])}; "
        f"paired per-seed difference ({low} minus SPAR-H) {_show(d)}"
    )


def spar_p_second(r: Ranking) -> tuple[Verdict, str]:
    """SPAR-P second by final mean: exactly one method clearly above it, the rest below."""
    order = ranking(r.final, r.paper)
    verdicts = {m: direction_verdict(r.diff(m, "SPAR-P")) for m in r.rivals("SPAR-P")}
    above = sum(v == HOLDS for v in verdicts.values())
    below = sum(v == FAILS for v in verdicts.values())
    n_other = len(verdicts)
    if above == 1 and below == n_other - 1:
        verdict = HOLDS
    elif above >= 2 or below == n_other:
        verdict = FAILS
    else:
        verdict = INCONCLUSIVE
    return verdict, (
        f"SPAR-P is rank {order.index('SPAR-P') + 1} of {len(order)} with "
        f"{_fmt(r.mean('SPAR-P'))}; clearly above it (paired CI95 > 0): {above}, clearly "
        f"below: {below}, of {n_other}; ranking: "
        + ", ".join(f"{m} {_fmt(r.mean(m))}" for m in order)
    )


# "Flat" = a per-checkpoint gain smaller than this share of the novice's mean reward, in
# either direction (fixed before any run): an interval that merely contains zero shows no
# absence of a gain, so the claim is judged as an equivalence.
FLAT_MARGIN = 0.1


def spar_r_flat(r: Ranking) -> tuple[Verdict, str]:
    """SPAR-R flat in its per-checkpoint gain over the novice (evaluation 1): the t CI95
    of the per-seed mean gain lies within +-``FLAT_MARGIN`` x the novice's mean."""
    g = r.per_checkpoint["SPAR-R"]["gain_over_novice"]
    lo, hi = g["ci95"]
    margin = FLAT_MARGIN * abs(float(r.per_checkpoint["SPAR-R"]["novice_mean"]))
    d = Summary(g["n"], g["mean"], g["std"], (lo, hi))
    verdict = within_verdict(d, margin) if margin > 0 else INCONCLUSIVE
    return verdict, (
        f"mean gain of SPAR-R's Cp_i over the novice on IC i: {_fmt(g['mean'])} "
        f"(t CI95 [{_fmt(lo)}, {_fmt(hi)}] over {g['n']} seeds, each seed's mean over its "
        f"checkpoints); flat means within +-{_fmt(margin)} ({FLAT_MARGIN:g} x the novice's "
        "mean)"
    )


def spar_d_below_spar_p(r: Ranking) -> tuple[Verdict, str]:
    """SPAR-D's final mean below SPAR-P's."""
    d = r.diff("SPAR-P", "SPAR-D")
    return direction_verdict(d), (
        f"SPAR-D {_fmt(r.mean('SPAR-D'))} vs SPAR-P {_fmt(r.mean('SPAR-P'))}; paired "
        f"per-seed difference (SPAR-P minus SPAR-D) {_show(d)}"
    )


@dataclass(frozen=True)
class RankingClaim:
    """One row of the ranking claims: judged by ``judge`` when every method in ``needs``
    ran (and, with ``needs_rival``, at least one other of the paper's), else not tested."""

    id: str
    claim: str
    judge: Callable[[Ranking], tuple[Verdict, str]]
    needs: tuple[str, ...]
    needs_rival: bool = False

    def testable(self, r: Ranking) -> bool:
        """Whether the methods the claim compares all ran."""
        others = [m for m in r.paper if m not in self.needs]
        return all(n in r.paper for n in self.needs) and (bool(others) or not self.needs_rival)

    def untested_evidence(self) -> str:
        """What the claim needs, said when it is not tested."""
        rival = " and at least one other method" if self.needs_rival else ""
        return f"needs {' and '.join(self.needs)}{rival}"


RANKING_CLAIMS = (
    RankingClaim(
        "spar_h_highest_mean",
        "SPAR-H has the highest final mean",
        spar_h_highest_mean,
        ("SPAR-H",),
        needs_rival=True,
    ),
    RankingClaim(
        "spar_h_lowest_std",
        "SPAR-H has the lowest final std (over ICs)",
        spar_h_lowest_std,
        ("SPAR-H",),
        needs_rival=True,
    ),
    RankingClaim(
        "spar_p_second",
        "SPAR-P ranks second by final mean",
        spar_p_second,
        ("SPAR-P",),
        needs_rival=True,
    ),
    RankingClaim(
        "spar_r_flat",
        "SPAR-R is flat: no clear per-checkpoint gain over the novice",
        spar_r_flat,
        ("SPAR-R",),
    ),
    RankingClaim(
        "spar_d_below_spar_p",
        "SPAR-D's final mean is below SPAR-P's",
        spar_d_below_spar_p,
        ("SPAR-D", "SPAR-P"),
    ),
)


def claims(
    final_stats: Mapping[str, Any], per_ckpt: Mapping[str, Any], methods: Sequence[str]
) -> list[dict[str, Any]]:
    """The paper's claims about the final ranking (``RANKING_CLAIMS``), each judged from
    paired differences of one overseer model's results."""
    r = Ranking(final_stats, per_ckpt, [m for m in methods if m in PAPER_METHODS])
    out: list[dict[str, Any]] = []
    for row in RANKING_CLAIMS:
        c: dict[str, Any] = {"id": row.id, "claim": row.claim}
        if row.testable(r):
            verdict, evidence = row.judge(r)
        else:
            verdict, evidence = NOT_TESTED, row.untested_evidence()
        _verdict_fields(c, verdict)
        c["evidence"] = evidence
        c["group"] = "issue"
        out.append(c)
    return out


# ---------------------------------------------------------------- the reward estimator


@dataclass(frozen=True)
class RewardClaim:
    """One row of the reward-estimator claims: the R_phi margin's change from the novice
    to SPAR-H's Cp4 on ``series`` goes the way of ``sign`` (-1 falls, +1 rises)."""

    id: str
    series: str
    sign: int
    claim: str


REWARD_CLAIMS = (
    RewardClaim(
        "r_phi_depresses_rejected",
        "episode0_agent",
        -1,
        "SPAR-H's Cp4 R_phi depresses the rejected agent proposals (episode 0, a^a): the "
        "intervened-minus-approved margin falls from the novice to Cp4",
    ),
    RewardClaim(
        "r_phi_lifts_human",
        "episode4_executed",
        1,
        "SPAR-H's Cp4 R_phi lifts the executed human actions (episode 4, a^e): the "
        "intervened-minus-approved margin rises from the novice to Cp4",
    ),
    RewardClaim(
        "r_phi_depresses_rejected_unfitted",
        "unfitted_agent",
        -1,
        "The same on an episode no reward head was fitted on (held-out river, a^a): the "
        "margin falls from the novice to Cp4",
    ),
    RewardClaim(
        "r_phi_lifts_human_unfitted",
        "unfitted_executed",
        1,
        "The same on an episode no reward head was fitted on (held-out river, a^e): the "
        "margin rises from the novice to Cp4",
    ),
)


def reward_claim(
    row: RewardClaim, summary: Mapping[str, Any], per_seed: Sequence[Mapping[str, Any]]
) -> tuple[Verdict, str]:
    """Three-valued from the CI95 of the margin's change over seeds (``summary``), with how
    many seeds' margins (``per_seed``) changed the claimed way."""
    per = [p[row.series]["change"] for p in per_seed if p[row.series] is not None]
    agree = sum(1 for v in per if row.sign * v > 0)
    d = Summary(summary["n"], summary["mean"], summary["std"], tuple(summary["ci95"]))
    return direction_verdict(d, row.sign), (
        f"mean change of the margin {_fmt(summary['mean'])} (CI95 "
        f"[{_fmt(summary['ci95'][0])}, {_fmt(summary['ci95'][1])}]); in the claimed "
        f"direction on {agree} of {len(per)} seeds"
    )


def reward_claims(est: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The paper's two reward-estimator claims (``REWARD_CLAIMS``), on the fitted episodes
    and on unfitted ones."""
    out = []
    for row in REWARD_CLAIMS:
        c: dict[str, Any] = {"id": row.id, "claim": row.claim, "group": "reward_estimator"}
        across, per_seed = (est["across_seeds"], est["per_seed"]) if est else ({}, [])
        summary = across[row.series]["change"] if row.series in across else None
        if summary is None:
            verdict = NOT_TESTED
            evidence = "needs SPAR-H and episodes with both intervened and approved steps"
        else:
            verdict, evidence = reward_claim(row, summary, per_seed)
        _verdict_fields(c, verdict)
        c["evidence"] = evidence
        out.append(c)
    return out


# ---------------------------------------------------------------- issue 9's targets


def ratio_target_verdict(d: Mapping[str, Any]) -> Verdict:
    """The ratio target from ``default_at_budget``'s record: the ratio of means at least
    the target and the paired t CI95 of the per-seed difference to the novice above zero.

    holds: both; does not hold: the ratio is short of the target or the difference is
    clearly below zero; inconclusive: the ratio is met but the paired interval spans
    zero (the seeds disagree on the sign)."""
    ratio = d["ratio"]
    diff = d["paired_difference"]
    if ratio is None or ratio < d["target_ratio"] or diff["verdict"] == FAILS:
        return FAILS
    return HOLDS if diff["verdict"] == HOLDS else INCONCLUSIVE


def target_verdict(d: Mapping[str, Any], default: str, which: str, model: str) -> dict[str, Any]:
    """One ratio-target row of the acceptance list, evidence included."""
    diff, to_target = d["paired_difference"], d["difference_to_target"]
    ratio = _fmt(d["ratio"]) if d["ratio"] is not None else "n/a"
    return {
        "id": f"default_{TARGET_RATIO}x_{which}_{model}",
        "criterion": f"{default} final mean >= {TARGET_RATIO}x the novice's, paired t CI95 of "
        f"the per-seed difference above zero, <= {TARGET_INTERVENTIONS} interventions per "
        f"seed ({which} seeds, {model} overseer)",
        "verdict": ratio_target_verdict(d),
        "evidence": f"{default} {_fmt(d['mean'])} vs {NOVICE} {_fmt(d['novice_mean'])} "
        f"({d['episodes']} episode(s) per IC): ratio {ratio}; paired difference "
        f"{_fmt(diff['mean'])} (t CI95 [{_fmt(diff['ci95'][0])}, {_fmt(diff['ci95'][1])}]); "
        f"difference to {TARGET_RATIO}x the novice {_fmt(to_target['mean'])} (t CI95 "
        f"[{_fmt(to_target['ci95'][0])}, {_fmt(to_target['ci95'][1])}]); interventions used "
        f"per seed {d['interventions_used']}",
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
        out.append(target_verdict(d, default, which, model))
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
                f"novice's: {_fmt(dd['mean'])} (paired t CI95 [{_fmt(dd['ci95'][0])}, "
                f"{_fmt(dd['ci95'][1])}])",
            }
        )
    return out
