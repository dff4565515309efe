"""The validation gate's verdicts on the simulated flights: paired tests, the sequential
rule applied look by look, the checks as they stood where the gate stopped, the power
the report states, and the report's ``simulated`` section.

Nothing here flies: the candidate's and the reference's episodes come from
``core.learn.validation_gate``; the statistics are ``core.learn.gate_statistics``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

from core.learn.gate_settings import GateCheck, GateSettings
from core.learn.gate_statistics import (
    PairedTest,
    SafetyTest,
    SequentialRule,
    paired_t_test,
    safety_test,
    simulated_power,
)
from core.learn.rollout import EvalResult

TEST_DESCRIPTION: Final = (
    "paired episodes (same IC, same sampling stream); reward and coverage: one-sided paired"
    " t-test of 'candidate worse' and a floor relative to the reference's mean; safety: exact"
    " one-sided McNemar test on the episodes only one of the two ended by a safety violation;"
    " group-sequential: an interim look stops at p < interim_alpha (fail when worse, pass when"
    " the reward is better and nothing worse), the last fails at p < alpha or below a floor"
)


@dataclass(frozen=True)
class PairedComparison:
    """The three paired tests over the first ``n`` episodes."""

    reward: PairedTest
    coverage: PairedTest
    safety: SafetyTest

    @property
    def n(self) -> int:
        """Pairs compared."""
        return self.reward.n

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {
            "episodes": self.n,
            "reward": self.reward.to_dict(),
            "coverage": self.coverage.to_dict(),
            "safety": self.safety.to_dict(),
        }


def compare_paired(candidate: EvalResult, reference: EvalResult) -> PairedComparison:
    """Candidate's episodes against the reference's first ones (the same specs, in order)."""
    ref = reference.episodes[: len(candidate.episodes)]
    pairs = list(zip(candidate.episodes, ref, strict=True))
    for c, r in pairs:
        if (c.river_seed, c.ic_seed) != (r.river_seed, r.ic_seed):
            raise ValueError(
                f"unpaired episodes: {c.river_seed}/{c.ic_seed} vs {r.river_seed}/{r.ic_seed}"
            )
    return PairedComparison(
        reward=paired_t_test(
            [c.total_reward for c, _ in pairs], [r.total_reward for _, r in pairs]
        ),
        coverage=paired_t_test([c.coverage for c, _ in pairs], [r.coverage for _, r in pairs]),
        safety=safety_test(
            [c.ended_unsafely for c, _ in pairs],
            [r.ended_unsafely for _, r in pairs],
        ),
    )


@dataclass(frozen=True)
class LookVerdict:
    """What the rule decided at one look: ``decision`` is fail, pass or continue."""

    decision: str
    decisive: bool  # the reward is better at p < interim_alpha
    final: bool
    level: float  # the p-value a "worse" must fall under at this look
    below_floor: dict[str, bool]


def judge_look(cmp: PairedComparison, rule: SequentialRule, *, final: bool) -> LookVerdict:
    """Apply the sequential rule to one look's comparison."""
    level = rule.alpha if final else rule.interim_alpha
    worse = cmp.reward.p_worse < level or cmp.coverage.p_worse < level or cmp.safety.p_worse < level
    below = {
        name: test.candidate_mean < rule.floor(test.reference_mean)
        for name, test in (("reward", cmp.reward), ("coverage", cmp.coverage))
    }
    decisive = cmp.reward.p_better < rule.interim_alpha
    if final:
        return LookVerdict(
            "fail" if worse or any(below.values()) else "pass", decisive, True, level, below
        )
    if worse:
        return LookVerdict("fail", decisive, False, level, below)
    no_doubt = (
        cmp.coverage.p_worse >= rule.alpha
        and cmp.safety.p_worse >= rule.alpha
        and not any(below.values())
    )
    if decisive and no_doubt:
        return LookVerdict("pass", True, False, level, below)
    return LookVerdict("continue", decisive, False, level, below)


def simulated_checks(
    cmp: PairedComparison, verdict: LookVerdict, rule: SequentialRule, look: int, looks: int
) -> list[GateCheck]:
    """The three simulated checks as they stood at the look where the gate stopped."""
    where = f"{cmp.n} paired episodes, look {look} of {looks}"
    checks = []
    for name, test, digits in (("reward", cmp.reward, 2), ("coverage", cmp.coverage, 3)):
        worse = test.p_worse < verdict.level
        below = verdict.final and verdict.below_floor[name]
        floor = rule.floor(test.reference_mean)
        detail = (
            f"mean {name} {test.candidate_mean:.{digits}f} vs reference"
            f" {test.reference_mean:.{digits}f} over {where}: paired t one-sided"
            f" p(worse) = {test.p_worse:.2g}"
            + (f" < {verdict.level:g}" if worse else f" (fails below {verdict.level:g})")
            + f"; floor {rule.relative_floor:g} x reference = {floor:.{digits}f}"
            + (
                " (not reached)"
                if below
                else ""
                if verdict.final
                else " (checked at the last look)"
            )
        )
        checks.append(GateCheck(f"simulated_{name}", not (worse or below), detail))
    s = cmp.safety
    worse = s.p_worse < verdict.level
    detail = (
        f"safety-violation endings {s.candidate_violations} vs reference"
        f" {s.reference_violations} of {where} ({s.candidate_only} only the candidate's,"
        f" {s.reference_only} only the reference's): McNemar one-sided p(worse) ="
        f" {s.p_worse:.2g}"
        + (f" < {verdict.level:g}" if worse else f" (fails below {verdict.level:g})")
    )
    checks.append(GateCheck("simulated_safety", not worse, detail))
    return checks


def gate_power(reference: EvalResult, settings: GateSettings) -> dict[str, Any]:
    """The rule's power against a ``detectable_drop`` and its false-failure rate, simulated
    from the reference's own per-episode rewards (``gate_statistics.simulated_power``)."""
    rewards = [e.total_reward for e in reference.episodes]
    rule = settings.rule
    n = settings.power_simulations
    return {
        "drop": settings.detectable_drop,
        "power": simulated_power(rewards, rule, drop=settings.detectable_drop, simulations=n),
        "false_failure": simulated_power(rewards, rule, drop=0.0, simulations=n, seed=1),
        "simulations": n,
        "model": (
            "reward check alone; both policies' episodes drawn independently from the"
            " reference's per-episode rewards, the candidate's scaled by 1 - drop (pairing"
            " ignored: a lower bound on the paired test's power)"
        ),
    }


@dataclass(frozen=True)
class PairedFlights:
    """The candidate's flights, the reference's, and the looks that led to the verdict."""

    candidate: EvalResult
    reference: EvalResult
    looks: list[tuple[PairedComparison, LookVerdict]]

    @property
    def complete(self) -> bool:
        """The candidate flew every spec (no early stop)."""
        return len(self.candidate.episodes) == len(self.reference.episodes)


def simulated_record(flights: PairedFlights, settings: GateSettings) -> dict[str, Any]:
    """The report's ``simulated`` section: test, looks, verdict, means side by side, power."""
    cmp, verdict = flights.looks[-1]
    n = cmp.n
    paired_ref = EvalResult("active", flights.reference.episodes[:n])
    return {
        "test": TEST_DESCRIPTION,
        "alpha": settings.alpha,
        "interim_alpha": settings.interim_alpha,
        "relative_floor": settings.relative_floor,
        "episodes": n,
        "episodes_planned": len(flights.reference.episodes),
        "looks": [{**c.to_dict(), "decision": v.decision} for c, v in flights.looks],
        "stopped_at_look": len(flights.looks),
        "decision": verdict.decision,
        "decisive": verdict.decision == "pass" and verdict.decisive,
        "candidate": _eval_summary(flights.candidate),
        "active": _eval_summary(paired_ref),
        "reference_all": _eval_summary(flights.reference),
        "floors": {
            "reward": settings.rule.floor(cmp.reward.reference_mean),
            "coverage": settings.rule.floor(cmp.coverage.reference_mean),
        },
        "power": gate_power(flights.reference, settings),
    }


def _eval_summary(result: EvalResult) -> dict[str, Any]:
    record = result.to_dict()
    return {
        "episodes": len(result.episodes),
        "mean_coverage": result.mean_coverage,
        "mean_reward": result.mean_reward,
        "std_reward": record["std_reward"],
        "mean_steps": result.mean_steps,
        "end_reasons": record["end_reasons"],
        "safety_violations": sum(e.ended_unsafely for e in result.episodes),
    }
