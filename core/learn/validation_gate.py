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

This module flies the gate's episodes (``evaluate_policy``: ``core.runner.fly_episode``
on a ``sim_rig``, the one step loop) and writes the report; the settings and held-out
specs are ``core.learn.gate_settings`` (re-exported here: they are the gate's public
face), the verdicts on the flights ``core.learn.gate_verdicts``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import torch

from core.buffer import HitlBuffer
from core.learn.batch import build_batch
from core.learn.gate_settings import (
    GateCheck,
    GateSettings,
    gate_specs,
)
from core.learn.gate_verdicts import (
    LookVerdict,
    PairedComparison,
    PairedFlights,
    compare_paired,
    judge_look,
    simulated_checks,
    simulated_record,
)
from core.learn.rollout import EnvFactory, EvalResult, evaluate_policy
from core.learn.seeds import EpisodeSpec
from core.model import RiverNet
from core.model.checkpoint import CheckpointError, CheckpointSource, config_diff, load_checkpoint

__all__ = [
    "ActiveEvalCache",
    "FlightKey",
    "GateReport",
    "LookCallback",
    "ShadowEpisodes",
    "ShadowFigures",
    "flight_key",
    "fly_paired",
    "fly_specs",
    "load_candidate",
    "losses_check",
    "reference_flights",
    "run_gate",
    "shadow_agreement",
    "shadow_record",
    "weights_check",
]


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
    path: CheckpointSource, expected_sha256: str, active: RiverNet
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


def run_gate(
    *,
    candidate_path: CheckpointSource,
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
