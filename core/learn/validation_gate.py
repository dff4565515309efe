"""The validation gate a candidate checkpoint passes before it may be promoted.

Checks, in order (each a ``GateCheck`` in the report):
1. ``losses_finite``: every epoch's loss of the retrain was finite;
2. ``weights_finite``: every parameter of the candidate is finite;
3. ``hash``: the file on disk hashes to the sha256 the registry holds (``load_checkpoint``
   also checks the file's own seal);
4. ``architecture``: the candidate's config equals the active one's, so a running
   sortie can swap it in (``PolicySlot`` refuses anything else);
5. ``simulated``: candidate and active fly the same fixed held-out ICs (greedy, on
   rivers of ``GATE_RIVER_SEEDS`` that none of the training sorties flew); the
   candidate's mean coverage may fall below the active one's by at most ``margin``.

The shadow evaluation is reported, not gated: replayed over recorded sorties the
candidate was not trained on, how often its greedy action equals the overseer's action
at intervened steps, and the approved proposal at reviewed, approved steps, beside the
active checkpoint's figures. It tells an admin whether the corrections were learned.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import torch

from core.buffer import HitlBuffer
from core.learn.batch import build_batch
from core.learn.rollout import EnvFactory, EvalResult, evaluate_policy
from core.learn.seeds import EpisodeSpec, check_eval_seeds
from core.model import RiverNet
from core.model.checkpoint import CheckpointError, config_diff, load_checkpoint

# A band of the evaluation rivers kept for the gate: no benchmark reports on it, and
# pretraining never sees an evaluation river (core.learn.seeds).
GATE_RIVER_SEEDS: Final = range(900, 1_000)


class GateSettingsError(ValueError):
    """Gate settings out of range, or too few held-out rivers left."""


@dataclass(frozen=True)
class GateSettings:
    """How strict and how large the gate is."""

    margin: float = 0.05  # coverage fraction the candidate may lose against the active one
    n_rivers: int = 4
    ics_per_river: int = 3
    preset: str = "medium"
    shadow_sorties: int = 5  # recent sorties replayed for the shadow evaluation
    eval_seed: int = 0  # policy sampling seed (greedy flights do not sample)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and 0.0 <= self.margin <= 1.0):
            raise GateSettingsError(f"margin must be in [0, 1], got {self.margin!r}")
        for name in ("n_rivers", "ics_per_river"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise GateSettingsError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.shadow_sorties, int) or self.shadow_sorties < 0:
            raise GateSettingsError(f"shadow_sorties must be >= 0, got {self.shadow_sorties!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


FULL_GATE: Final = GateSettings()
# The online fast path: two ICs on one river, so retrain + gate + swap fit in seconds.
FAST_GATE: Final = GateSettings(n_rivers=1, ics_per_river=2, shadow_sorties=2)


def gate_specs(settings: GateSettings, exclude_rivers: Iterable[int] = ()) -> list[EpisodeSpec]:
    """The fixed held-out ICs: the first gate rivers no training sortie flew, ICs 0..k-1."""
    excluded = set(exclude_rivers)
    rivers = [r for r in GATE_RIVER_SEEDS if r not in excluded][: settings.n_rivers]
    if len(rivers) < settings.n_rivers:
        raise GateSettingsError(
            f"only {len(rivers)} gate rivers are not in the training data; need {settings.n_rivers}"
        )
    check_eval_seeds(rivers)
    return [EpisodeSpec(r, i) for r in rivers for i in range(settings.ics_per_river)]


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, stored with the checkpoint."""
        return {
            "passed": self.passed,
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


def simulated_check(
    candidate: EvalResult, active: EvalResult, margin: float
) -> tuple[GateCheck, dict[str, Any]]:
    """Candidate's mean coverage >= active's - margin, on the same specs."""
    floor = active.mean_coverage - margin
    passed = candidate.mean_coverage >= floor
    detail = (
        f"mean coverage {candidate.mean_coverage:.3f} vs active {active.mean_coverage:.3f}"
        f" (floor {floor:.3f} with margin {margin})"
    )
    record = {
        "episodes": len(candidate.episodes),
        "candidate": _eval_summary(candidate),
        "active": _eval_summary(active),
        "floor": floor,
    }
    return GateCheck("simulated", passed, detail), record


def _eval_summary(result: EvalResult) -> dict[str, Any]:
    return {
        "mean_coverage": result.mean_coverage,
        "mean_reward": result.mean_reward,
        "mean_steps": result.mean_steps,
        "end_reasons": result.to_dict()["end_reasons"],
    }


def evaluate_on_specs(
    env_factory: EnvFactory, net: RiverNet, specs: Sequence[EpisodeSpec], seed: int, name: str
) -> EvalResult:
    """Fly ``net`` greedily on every spec (no overseer)."""
    return evaluate_policy(env_factory, net, specs, greedy=True, seed=seed, name=name)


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


# Gate flights are deterministic (greedy, fixed specs): a worker keys them by (sha256,
# specs) and flies each checkpoint once, not for every candidate. The candidate's own
# flights are kept too: in online mode it is promoted and becomes the next job's active.
ActiveEvalCache = dict[tuple[str, tuple[EpisodeSpec, ...]], EvalResult]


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
) -> GateReport:
    """Run every check on the stored candidate file; the flights only if the file is sound."""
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
    key = (active_sha256, specs)
    active_result = cache.get(key) if cache is not None else None
    if active_result is None:
        active_result = evaluate_on_specs(env_factory, active, specs, settings.eval_seed, "active")
        if cache is not None:
            cache[key] = active_result
    cand = evaluate_on_specs(env_factory, net, specs, settings.eval_seed, "candidate")
    if cache is not None:
        cache[(candidate_sha256, specs)] = replace(cand, name="active")
    check, report.simulated = simulated_check(cand, active_result, settings.margin)
    report.checks.append(check)
    report.shadow = shadow_record(net, active, shadow)
    return report
