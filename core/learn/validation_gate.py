"""The validation gate a candidate checkpoint passes before it may be promoted.

Checks, in order (each a ``GateCheck`` in the report):
1. ``losses_finite``: every epoch's loss of the retrain was finite;
2. ``weights_finite``: every parameter of the candidate is finite;
3. ``hash``: the file on disk hashes to the sha256 the registry holds (``load_checkpoint``
   also checks the file's own seal);
4. ``architecture``: the candidate's config equals the reference's, so a running sortie
   can swap it in (``PolicySlot`` refuses anything else);
5. ``simulated_reward``, ``simulated_coverage``, ``simulated_safety``: candidate and
   reference (the active checkpoint) fly the same held-out episodes (rivers of
   ``GATE_RIVER_SEEDS`` no training sortie flew; the same IC and the same sampling stream
   for both, so each episode is a pair), sampling their actions as every sortie and the
   benchmark do. Reward and coverage: a one-sided paired t-test of "worse" and a floor
   relative to the reference's mean; safety: an exact one-sided McNemar test of "ends by a
   safety violation more often". The episodes come in ``looks`` groups; an interim look
   stops on decisive evidence (``core.learn.gate_statistics``). The report states the
   test, every look's figures and the power to fail a candidate 20 % worse, computed by
   simulation from the reference's own per-episode rewards.

Greedy flights are not what a policy flies: the shipped novice's argmax drifts out of the
corridor on 19 of its manifest's 20 ICs (6.75 reward) where its sampled flights score
14.75, and on the gate's ICs 12 of 12 (3.67). The gate samples, as the sorties do.

The shadow evaluation is reported, not gated: replayed over recorded sorties the
candidate was not trained on, how often its greedy action equals the overseer's action
at intervened steps, and the approved proposal at reviewed, approved steps, beside the
reference checkpoint's figures. It tells an admin whether the corrections were learned.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import torch

from core.buffer import HitlBuffer
from core.learn.batch import build_batch
from core.learn.gate_statistics import (
    GateRuleError,
    PairedTest,
    SafetyTest,
    SequentialRule,
    paired_t_test,
    safety_test,
    simulated_power,
)
from core.learn.rollout import EnvFactory, EvalResult, evaluate_policy
from core.learn.seeds import EpisodeSpec, check_eval_seeds
from core.model import RiverNet
from core.model.checkpoint import CheckpointError, config_diff, load_checkpoint

# A band of the evaluation rivers kept for the gate: no benchmark reports on it, and
# pretraining never sees an evaluation river (core.learn.seeds).
GATE_RIVER_SEEDS: Final = range(900, 1_000)

TEST_DESCRIPTION: Final = (
    "paired episodes (same IC, same sampling stream); reward and coverage: one-sided paired"
    " t-test of 'candidate worse' and a floor relative to the reference's mean; safety: exact"
    " one-sided McNemar test on the episodes only one of the two ended by a safety violation;"
    " group-sequential: an interim look stops at p < interim_alpha (fail when worse, pass when"
    " the reward is better and nothing worse), the last fails at p < alpha or below a floor"
)


class GateSettingsError(ValueError):
    """Gate settings out of range, or too few held-out rivers left."""


@dataclass(frozen=True)
class GateSettings:
    """How strict and how large the gate is.

    The default size is what fails a candidate 20 % worse on reward with a power of about
    0.9 against the shipped novice's spread (each report states its own power).
    """

    n_rivers: int = 16
    ics_per_river: int = 12
    preset: str = "medium"
    greedy: bool = False  # sampled flights, as sorties fly (see the module docstring)
    alpha: float = 0.05  # each check's one-sided level at the last look
    interim_alpha: float = 0.001  # decisive evidence: stops at an interim look
    relative_floor: float = 0.8  # candidate mean reward / coverage >= 0.8 x the reference's
    looks: int = 3
    detectable_drop: float = 0.2  # the drop whose detection power the report states
    power_simulations: int = 2_000
    shadow_sorties: int = 5  # recent sorties replayed for the shadow evaluation
    eval_seed: int = 0  # sampling stream of episode i: eval_seed + i, for both policies

    def __post_init__(self) -> None:
        for name in ("n_rivers", "ics_per_river", "power_simulations"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise GateSettingsError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.shadow_sorties, int) or self.shadow_sorties < 0:
            raise GateSettingsError(f"shadow_sorties must be >= 0, got {self.shadow_sorties!r}")
        if not (math.isfinite(self.detectable_drop) and 0.0 < self.detectable_drop <= 1.0):
            raise GateSettingsError(
                f"detectable_drop must be in (0, 1], got {self.detectable_drop!r}"
            )
        try:
            self.rule  # noqa: B018 -- builds (and so checks) the sequential rule
        except GateRuleError as exc:
            raise GateSettingsError(str(exc)) from exc

    @property
    def rule(self) -> SequentialRule:
        """The sequential rule these settings describe."""
        return SequentialRule(
            alpha=self.alpha,
            interim_alpha=self.interim_alpha,
            relative_floor=self.relative_floor,
            looks=self.looks,
        )

    @property
    def n_episodes(self) -> int:
        """Paired episodes at the last look."""
        return self.n_rivers * self.ics_per_river

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


FULL_GATE: Final = GateSettings()


def gate_specs(settings: GateSettings, exclude_rivers: Iterable[int] = ()) -> list[EpisodeSpec]:
    """The fixed held-out ICs: the first gate rivers no training sortie flew, ICs 0..k-1,
    IC-major, so that every look covers every river."""
    excluded = set(exclude_rivers)
    rivers = [r for r in GATE_RIVER_SEEDS if r not in excluded][: settings.n_rivers]
    if len(rivers) < settings.n_rivers:
        raise GateSettingsError(
            f"only {len(rivers)} gate rivers are not in the training data; need {settings.n_rivers}"
        )
    check_eval_seeds(rivers)
    return [EpisodeSpec(r, i) for i in range(settings.ics_per_river) for r in rivers]


@dataclass(frozen=True)
class GateCheck:
    """One check of the gate and why it passed or failed."""

    name: str
    passed: bool
    detail: str


@dataclass(frozen=True)
class ShadowFigures:
    """Agreement of one policy's greedy action with the overseer on recorded steps."""

    intervened_steps: int
    agree_intervened: float | None  # share equal to a^h at intervened steps
    approved_steps: int
    agree_approved: float | None  # share equal to the approved a^a at reviewed steps


@dataclass(frozen=True)
class ShadowEpisodes:
    """Recorded sorties for the shadow evaluation; ``reviewed[e][t]``: someone decided."""

    sortie_ids: tuple[int, ...]
    buffer: HitlBuffer
    reviewed: tuple[tuple[bool, ...], ...]


@dataclass
class GateReport:
    """Everything the gate found; ``passed`` iff every check passed."""

    checks: list[GateCheck] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    simulated: dict[str, Any] | None = None
    shadow: dict[str, Any] | None = None

    @property
    def passed(self) -> bool:
        """All checks passed (and there was at least one)."""
        return bool(self.checks) and all(c.passed for c in self.checks)

    @property
    def failures(self) -> list[str]:
        """'name: detail' of every failed check."""
        return [f"{c.name}: {c.detail}" for c in self.checks if not c.passed]

    @property
    def decisive(self) -> bool:
        """Passed, and the candidate's reward is better at p < interim_alpha."""
        return self.passed and bool(self.simulated and self.simulated.get("decisive"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, stored with the checkpoint."""
        return {
            "passed": self.passed,
            "decisive": self.decisive,
            "failures": self.failures,
            "checks": [asdict(c) for c in self.checks],
            "settings": self.settings,
            "simulated": self.simulated,
            "shadow": self.shadow,
        }


def losses_check(loss_per_epoch: Sequence[float]) -> GateCheck:
    """Every epoch's loss is finite."""
    bad = [i + 1 for i, v in enumerate(loss_per_epoch) if not math.isfinite(v)]
    if bad:
        return GateCheck("losses_finite", False, f"non-finite loss at epochs {bad}")
    return GateCheck("losses_finite", True, f"{len(loss_per_epoch)} epochs, all finite")


def weights_check(net: RiverNet) -> GateCheck:
    """Every parameter is finite."""
    bad = [name for name, p in net.named_parameters() if not bool(torch.isfinite(p).all())]
    if bad:
        return GateCheck("weights_finite", False, f"non-finite values in {bad}")
    return GateCheck("weights_finite", True, "all parameters finite")


def load_candidate(
    path: str | Path, expected_sha256: str, active: RiverNet
) -> tuple[list[GateCheck], RiverNet | None]:
    """The hash and architecture checks; the candidate net when both pass."""
    try:
        net, meta = load_checkpoint(path)
    except CheckpointError as exc:
        return [GateCheck("hash", False, str(exc))], None
    if meta.sha256 != expected_sha256:
        detail = f"file hashes to {meta.sha256}, the registry holds {expected_sha256}"
        return [GateCheck("hash", False, detail)], None
    checks = [GateCheck("hash", True, f"sha256 {expected_sha256[:12]}... verified")]
    if net.cfg != active.cfg:
        diff = config_diff(active.cfg, net.cfg)
        checks.append(GateCheck("architecture", False, f"differs from the active one: {diff}"))
        return checks, None
    checks.append(GateCheck("architecture", True, "same config as the active checkpoint"))
    return checks, net


@torch.no_grad()
def shadow_agreement(net: RiverNet, episodes: ShadowEpisodes) -> ShadowFigures:
    """Replay ``net`` over recorded observations (as flown: previous executed actions)."""
    b = build_batch(episodes.buffer, net.cfg)
    z, _ = net.encode(b.obs, b.prev_actions)  # (N, T, 64)
    greedy = net.policy_logits(z).argmax(-1)  # (N, T, 4)
    reviewed = torch.zeros_like(b.valid)
    pairs = zip(episodes.reviewed, episodes.buffer.episodes, strict=True)
    kept = [list(r) for r, ep in pairs if ep]  # build_batch drops empty episodes too
    for i, row in enumerate(kept):
        reviewed[i, : len(row)] = torch.tensor(row, dtype=torch.bool)
    intervened = b.valid & b.intervened
    approved = b.valid & ~b.intervened & reviewed
    match_h = (greedy == b.human).all(-1)  # (N, T), a^h at intervened steps
    match_a = (greedy == b.agent).all(-1)  # (N, T)
    n_i, n_a = int(intervened.sum()), int(approved.sum())
    return ShadowFigures(
        intervened_steps=n_i,
        agree_intervened=float((match_h & intervened).sum()) / n_i if n_i else None,
        approved_steps=n_a,
        agree_approved=float((match_a & approved).sum()) / n_a if n_a else None,
    )


def shadow_record(
    candidate: RiverNet, active: RiverNet, episodes: ShadowEpisodes | None
) -> dict[str, Any]:
    """The shadow evaluation of candidate and active side by side (informational)."""
    if episodes is None or not any(episodes.buffer.episodes):
        return {"sortie_ids": [], "note": "no recorded sortie outside the training data"}
    return {
        "sortie_ids": list(episodes.sortie_ids),
        "candidate": asdict(shadow_agreement(candidate, episodes)),
        "active": asdict(shadow_agreement(active, episodes)),
    }


# Gate flights are deterministic (fixed specs, seeded sampling streams): a worker keys
# them by (sha256, specs, how they are flown) and flies each reference once, not for every
# candidate. A candidate's complete flights are kept too: in online mode it is promoted
# and becomes the next job's reference.
FlightKey = tuple[str, tuple[EpisodeSpec, ...], bool, int]
ActiveEvalCache = dict[FlightKey, EvalResult]


def flight_key(sha256: str, specs: Sequence[EpisodeSpec], settings: GateSettings) -> FlightKey:
    """What identifies a checkpoint's gate flights."""
    return (sha256, tuple(specs), settings.greedy, settings.eval_seed)


def fly_specs(
    env_factory: EnvFactory,
    net: RiverNet,
    specs: Sequence[EpisodeSpec],
    settings: GateSettings,
    name: str,
    *,
    start: int = 0,
) -> EvalResult:
    """Fly ``net`` alone on ``specs[start:]``; episode i samples on stream eval_seed + i."""
    return evaluate_policy(
        env_factory,
        net,
        specs[start:],
        greedy=settings.greedy,
        seed=settings.eval_seed + start,
        name=name,
    )


def reference_flights(
    env_factory: EnvFactory,
    net: RiverNet,
    sha256: str,
    specs: Sequence[EpisodeSpec],
    settings: GateSettings,
    cache: ActiveEvalCache | None = None,
) -> EvalResult:
    """The reference's flights on every spec, from ``cache`` when it holds them."""
    key = flight_key(sha256, specs, settings)
    if cache is not None and key in cache:
        return cache[key]
    result = fly_specs(env_factory, net, specs, settings, "active")
    if cache is not None:
        cache[key] = result
    return result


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


# Told after each look (1-based look, episodes flown so far); it may raise to stop the gate.
LookCallback = Callable[[int, int], None]


def fly_paired(
    env_factory: EnvFactory,
    net: RiverNet,
    reference: EvalResult,
    specs: Sequence[EpisodeSpec],
    settings: GateSettings,
    on_look: LookCallback | None = None,
) -> PairedFlights:
    """Fly the candidate look by look against the reference's flights until the rule stops."""
    rule = settings.rule
    sizes = rule.look_sizes(len(specs))
    episodes: list[Any] = []
    looks: list[tuple[PairedComparison, LookVerdict]] = []
    for k, m in enumerate(sizes):
        part = fly_specs(env_factory, net, specs[:m], settings, "candidate", start=len(episodes))
        episodes.extend(part.episodes)
        cmp = compare_paired(EvalResult("candidate", tuple(episodes)), reference)
        verdict = judge_look(cmp, rule, final=k == len(sizes) - 1)
        looks.append((cmp, verdict))
        if on_look is not None:
            on_look(k + 1, m)
        if verdict.decision != "continue":
            break
    return PairedFlights(EvalResult("candidate", tuple(episodes)), reference, looks)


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


def run_gate(
    *,
    candidate_path: str | Path,
    candidate_sha256: str,
    loss_per_epoch: Sequence[float],
    active: RiverNet,
    active_sha256: str,
    env_factory: EnvFactory,
    settings: GateSettings,
    exclude_rivers: Iterable[int] = (),
    shadow: ShadowEpisodes | None = None,
    cache: ActiveEvalCache | None = None,
    on_look: LookCallback | None = None,
) -> GateReport:
    """Run every check on the stored candidate file; the flights only if the file is sound.

    ``on_look`` hears each look of the simulated checks (a worker shows it and stops a
    cancelled job there)."""
    report = GateReport(settings=settings.to_dict())
    report.checks.append(losses_check(loss_per_epoch))
    identity, net = load_candidate(candidate_path, candidate_sha256, active)
    if net is not None:
        report.checks.insert(1, weights_check(net))
    report.checks.extend(identity)
    if net is None or not report.passed:
        return report  # never fly weights that failed a structural check
    specs = tuple(gate_specs(settings, exclude_rivers))
    report.settings["specs"] = [asdict(s) for s in specs]
    reference = reference_flights(env_factory, active, active_sha256, specs, settings, cache)
    flights = fly_paired(env_factory, net, reference, specs, settings, on_look)
    if cache is not None and flights.complete:
        cache[flight_key(candidate_sha256, specs, settings)] = replace(
            flights.candidate, name="active"
        )
    cmp, verdict = flights.looks[-1]
    looks = len(settings.rule.look_sizes(len(specs)))
    report.checks.extend(simulated_checks(cmp, verdict, settings.rule, len(flights.looks), looks))
    report.simulated = simulated_record(flights, settings)
    report.shadow = shadow_record(net, active, shadow)
    return report
