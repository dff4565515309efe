"""The gate's verdict per look, from figures alone (no flight): when it stops, fails, passes."""

from __future__ import annotations

import pytest

from core.learn.gate_statistics import SequentialRule, paired_t_test, safety_test
from core.learn.gate_verdicts import PairedComparison, judge_look, simulated_checks

RULE = SequentialRule()  # alpha 0.05, interim 0.001, floor 0.8, 3 looks
REFERENCE = [float(10 + (i * 7) % 11) for i in range(64)]  # mean 15, spread 0..10


def comparison(
    candidate: list[float],
    *,
    unsafe: tuple[int, int] = (0, 0),
    reference: list[float] = REFERENCE,
) -> PairedComparison:
    """Candidate rewards against the reference's; coverage = reward / 120 (one segment
    each); ``unsafe`` = (episodes only the candidate ended unsafely, only the reference)."""
    only_c, only_r = unsafe
    n = len(candidate)
    cand_flags = [i < only_c for i in range(n)]
    ref_flags = [only_c <= i < only_c + only_r for i in range(n)]
    ref = reference[:n]
    return PairedComparison(
        reward=paired_t_test(candidate, ref),
        coverage=paired_t_test([c / 120 for c in candidate], [r / 120 for r in ref]),
        safety=safety_test(cand_flags, ref_flags),
    )


def noisy(shift: float) -> list[float]:
    return [r + shift + (1.0 if i % 2 else -1.0) for i, r in enumerate(REFERENCE)]


def test_an_interim_look_fails_a_decisively_worse_candidate():
    verdict = judge_look(comparison([0.0] * 64), RULE, final=False)
    assert verdict.decision == "fail" and verdict.level == 0.001


def test_an_interim_look_passes_only_a_decisively_better_candidate_with_nothing_worse():
    assert judge_look(comparison(noisy(+5)), RULE, final=False).decision == "pass"
    # Better reward, but more unsafe endings than noise allows: it flies on to the next look.
    risky = judge_look(comparison(noisy(+5), unsafe=(6, 0)), RULE, final=False)
    assert risky.decision == "continue" and risky.decisive


def test_a_small_significant_drop_continues_at_an_interim_look_and_fails_at_the_last():
    cmp = comparison(noisy(-0.3))  # t = -2.4: p ~ 0.01
    assert 0.001 < cmp.reward.p_worse < 0.05
    interim = judge_look(cmp, RULE, final=False)
    assert interim.decision == "continue" and not interim.decisive
    last = judge_look(cmp, RULE, final=True)
    assert last.decision == "fail" and last.level == 0.05


def test_the_last_look_fails_a_mean_below_the_floor_the_test_alone_would_pass():
    # Four episodes, 70 % of the reference's mean, differences too spread to be significant.
    cmp = comparison([30.0, 0.0, 0.0, 12.0], reference=[10.0, 20.0, 10.0, 20.0])
    assert cmp.reward.p_worse >= 0.05
    assert judge_look(cmp, RULE, final=False).decision == "continue"  # floors wait for the end
    below = judge_look(cmp, RULE, final=True)
    assert below.decision == "fail" and below.below_floor == {"reward": True, "coverage": True}
    checks = {c.name: c for c in simulated_checks(cmp, below, RULE, 3, 3)}
    assert "floor 0.8 x reference = 12.00" in checks["simulated_reward"].detail
    assert (
        not checks["simulated_reward"].passed
        and "(not reached)" in checks["simulated_reward"].detail
    )
    assert checks["simulated_safety"].passed


def test_the_last_look_passes_an_equal_candidate_and_fails_an_unsafe_one():
    assert judge_look(comparison(noisy(0.0)), RULE, final=True).decision == "pass"
    unsafe = judge_look(comparison(noisy(0.0), unsafe=(6, 0)), RULE, final=True)
    assert unsafe.decision == "fail"  # McNemar: 6 of 6 discordant pairs, p = 1/64
    checks = {
        c.name: c.passed
        for c in simulated_checks(comparison(noisy(0.0), unsafe=(6, 0)), unsafe, RULE, 3, 3)
    }
    assert checks == {
        "simulated_reward": True,
        "simulated_coverage": True,
        "simulated_safety": False,
    }


@pytest.mark.parametrize("final", [False, True])
def test_the_check_details_name_the_look_and_the_level(final):
    cmp = comparison([0.0] * 64)
    verdict = judge_look(cmp, RULE, final=final)
    detail = simulated_checks(cmp, verdict, RULE, 1, 3)[0].detail
    assert detail.startswith("mean reward 0.00 vs reference ")
    assert "64 paired episodes, look 1 of 3" in detail and f"< {verdict.level:g}" in detail
