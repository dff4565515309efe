"""The fast check: may an online candidate fly *this* sortie, seconds after it was trained?

The full gate (``core.learn.validation_gate``: 64-192 paired simulated flights, a minute
of CPU) decides what is promoted to the fleet and what new sorties start from. Online mode
cannot wait that long for the sortie that produced the labels, so its candidate may fly
that one sortie after these cheap checks, each a ``GateCheck``, in order:

1. ``losses_finite`` and ``weights_finite`` (the full gate's own checks);
2. ``architecture``: the candidate's config equals the flying net's (``PolicySlot``
   refuses anything else);
3. ``encoder_unchanged``: the GRU's weights equal the flying net's, bit for bit. The
   sortie's hidden state h_t was computed by the flying encoder and is kept across the
   swap; only an unchanged encoder keeps it valid (and keeps the sortie's recorded
   features z_t the candidate's own, which checks 4 and 5 read);
4. ``divergence``: the mean over this sortie's last ``kl_window`` states of
   KL(pi_cand(.|z_t) || pi_parent(.|z_t)), summed over the four branches, is at most
   ``max_mean_kl`` nats. A candidate is one bounded retrain away from the promoted
   checkpoint (its parent, which the full gate passed); a blown-up head is far from it;
5. ``labels_learned``: on this sortie's labels (interventions and answered queries, the
   overseer's action a^h), the candidate's mean log P(motion of a^h | z_t) (every raw
   action that flies that motion, as the product default learns it) is not below its
   parent's by more than ``label_margin``. These are labels it trained on: this is not a
   generalisation test, it catches an update that unlearns what it was shown (a sign
   error, a wrong target). Held-out agreement is the learner's own early stopping;
6. ``screen_safety``: candidate and parent fly the same ``screen_episodes`` short
   episodes (``screen_steps`` steps each) on held-out gate rivers no training sortie flew,
   paired as in the full gate (same IC, same sampling stream); the candidate may end by a
   safety violation (collision, out of volume, yaw over-deviation) in at most
   ``max_extra_violations`` more of them than the parent. Eight episodes cannot show a
   20 % drop (the full gate's job); they do show a policy that crashes or climbs out.

The parent's screen flights are deterministic (fixed specs and streams): ``ScreenCache``
keeps them by sha256, so each check flies the candidate only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from core.learn import losses as L
from core.learn.gate_settings import GATE_RIVER_SEEDS, GateCheck
from core.learn.rollout import EnvFactory
from core.learn.seeds import EpisodeSpec, check_eval_seeds
from core.learn.spar_q import motion_log_probs, motion_of
from core.learn.validation_gate import losses_check, weights_check
from core.model import RiverNet, canonical_actions
from core.runner import Episode, Unreviewed, fly_episode, sim_rig


class FastCheckError(ValueError):
    """Fast-check settings out of range, or too few held-out rivers left."""


@dataclass(frozen=True)
class FastCheckSettings:
    """How large and how strict the fast check is (defaults: ~0.4 s of flights per check)."""

    screen_rivers: int = 4
    screen_ics: int = 2
    screen_steps: int = 60  # 6 s of flight at the console's 10 Hz
    max_extra_violations: int = 1
    max_mean_kl: float = 3.0  # nats over 4 branches; a blow-up is tens (see bench/loop.py)
    kl_window: int = 300  # the sortie's most recent states the divergence is measured on
    label_margin: float = 0.05  # nats per label
    preset: str = "medium"
    eval_seed: int = 0

    def __post_init__(self) -> None:
        for name in ("screen_rivers", "screen_ics", "screen_steps", "kl_window"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise FastCheckError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.max_extra_violations, int) or self.max_extra_violations < 0:
            raise FastCheckError(
                f"max_extra_violations must be an int >= 0, got {self.max_extra_violations!r}"
            )
        for name in ("max_mean_kl", "label_margin"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise FastCheckError(f"{name} must be a finite number >= 0, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


FAST_CHECK: FastCheckSettings = FastCheckSettings()


def screen_specs(
    settings: FastCheckSettings, exclude_rivers: Iterable[int] = ()
) -> list[EpisodeSpec]:
    """The screen's episodes: the first gate rivers no training sortie flew, IC-major."""
    excluded = set(exclude_rivers)
    rivers = [r for r in GATE_RIVER_SEEDS if r not in excluded][: settings.screen_rivers]
    if len(rivers) < settings.screen_rivers:
        raise FastCheckError(f"only {len(rivers)} gate rivers are not in the training data")
    check_eval_seeds(rivers)
    return [EpisodeSpec(r, i) for i in range(settings.screen_ics) for r in rivers]


def fly_screen(
    env_factory: EnvFactory,
    net: RiverNet,
    specs: Sequence[EpisodeSpec],
    settings: FastCheckSettings,
) -> tuple[Episode, ...]:
    """``net`` alone on each spec for up to ``screen_steps`` steps; episode i samples on
    stream eval_seed + i (as the full gate's flights do)."""
    out = []
    for i, spec in enumerate(specs):
        rig = sim_rig(env_factory(spec.river_seed), Unreviewed(), ic_seed=spec.ic_seed)
        episode = fly_episode(
            rig, net, greedy=False, seed=settings.eval_seed + i, max_steps=settings.screen_steps
        )
        out.append(episode.without_record())
    return tuple(out)


ScreenKey = tuple[str, tuple[EpisodeSpec, ...], int, int]


@dataclass
class ScreenCache:
    """The parents' screen flights by (sha256, specs, steps, stream)."""

    flights: dict[ScreenKey, tuple[Episode, ...]] = field(default_factory=dict)

    def reference(
        self,
        env_factory: EnvFactory,
        net: RiverNet,
        sha256: str,
        specs: Sequence[EpisodeSpec],
        settings: FastCheckSettings,
    ) -> tuple[Episode, ...]:
        """The parent's flights, flown once per parent."""
        key = (sha256, tuple(specs), settings.screen_steps, settings.eval_seed)
        if key not in self.flights:
            self.flights[key] = fly_screen(env_factory, net, specs, settings)
        return self.flights[key]


@dataclass(frozen=True)
class SortieStates:
    """What the fast check reads of the sortie: its features z_t (the flying encoder's GRU
    output, as the loop recorded them) and, on labelled steps, the overseer's action."""

    features: np.ndarray  # (T, latent) float32
    labelled: np.ndarray  # (T,) bool: an intervention or an answered query
    human: np.ndarray  # (T, 4) int, a^h (meaningful where labelled)


@dataclass
class FastCheckReport:
    """Every check of one candidate, and the seconds each group took."""

    checks: list[GateCheck] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """All checks ran and passed."""
        return bool(self.checks) and all(c.passed for c in self.checks)

    @property
    def failures(self) -> list[str]:
        """'name: detail' of every failed check."""
        return [f"{c.name}: {c.detail}" for c in self.checks if not c.passed]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (stored with the candidate it admitted)."""
        return {
            "passed": self.passed,
            "failures": self.failures,
            "checks": [asdict(c) for c in self.checks],
            "seconds": self.seconds,
            "figures": self.figures,
        }


def _encoder_check(candidate: RiverNet, flying: RiverNet) -> GateCheck:
    theirs = dict(flying.encoder.named_parameters())
    changed = [n for n, p in candidate.encoder.named_parameters() if not torch.equal(p, theirs[n])]
    if changed:
        return GateCheck(
            "encoder_unchanged", False, f"GRU weights {changed} differ: h_t would not carry over"
        )
    return GateCheck("encoder_unchanged", True, "the flying GRU: its hidden state carries over")


@torch.no_grad()
def _head_checks(
    candidate: RiverNet, parent: RiverNet, states: SortieStates, settings: FastCheckSettings
) -> tuple[list[GateCheck], dict[str, Any]]:
    z = torch.as_tensor(states.features[-settings.kl_window :], dtype=torch.float32)
    if len(z) == 0:
        return [GateCheck("divergence", False, "no state of this sortie to measure on")], {}
    cand, par = candidate.policy_logits(z), parent.policy_logits(z)
    kl = float(L.categorical_kl(cand, par).mean())
    checks = [
        GateCheck(
            "divergence",
            math.isfinite(kl) and kl <= settings.max_mean_kl,
            f"mean KL to the parent {kl:.3g} nats over {len(z)} states"
            f" (at most {settings.max_mean_kl})",
        )
    ]
    figures: dict[str, Any] = {"mean_kl": kl}
    idx = np.flatnonzero(states.labelled)
    if len(idx) == 0:
        checks.append(GateCheck("labels_learned", True, "no label in this sortie yet"))
        return checks, figures
    zl = torch.as_tensor(states.features[idx], dtype=torch.float32)
    human = canonical_actions(torch.as_tensor(states.human[idx], dtype=torch.long), parent.cfg)
    # The likelihood of the motion the overseer chose (every raw action that flies it), as
    # the product default learns it: a learner that moves probability between raw actions
    # of one motion has not unlearned the label.
    sw = parent.cfg.switches
    motion = motion_of(human, sw).unsqueeze(-1)
    ll_c = float(motion_log_probs(candidate.policy_logits(zl), sw).gather(-1, motion).mean())
    ll_p = float(motion_log_probs(parent.policy_logits(zl), sw).gather(-1, motion).mean())
    figures |= {"labels": len(idx), "label_logp_candidate": ll_c, "label_logp_parent": ll_p}
    ok = math.isfinite(ll_c) and ll_c >= ll_p - settings.label_margin
    checks.append(
        GateCheck(
            "labels_learned",
            ok,
            f"mean log P(motion of a^h) on this sortie's {len(idx)} labels {ll_c:.3f} vs the"
            f" parent's"
            f" {ll_p:.3f} (margin {settings.label_margin})",
        )
    )
    return checks, figures


def _screen_check(
    candidate: Sequence[Episode], reference: Sequence[Episode], settings: FastCheckSettings
) -> tuple[GateCheck, dict[str, Any]]:
    c_bad = sum(e.ended_unsafely for e in candidate)
    r_bad = sum(e.ended_unsafely for e in reference)
    figures = {
        "screen_episodes": len(candidate),
        "screen_violations_candidate": c_bad,
        "screen_violations_parent": r_bad,
        "screen_steps_candidate": sum(e.steps for e in candidate),
        "screen_steps_parent": sum(e.steps for e in reference),
    }
    ok = c_bad <= r_bad + settings.max_extra_violations
    detail = (
        f"safety-violation endings {c_bad} vs the parent's {r_bad} in {len(candidate)} paired"
        f" {settings.screen_steps}-step episodes (at most {settings.max_extra_violations} more)"
    )
    return GateCheck("screen_safety", ok, detail), figures


def fast_check(
    *,
    candidate: RiverNet,
    loss_per_epoch: Sequence[float],
    parent: RiverNet,
    parent_sha256: str,
    flying: RiverNet,
    states: SortieStates,
    env_factory: EnvFactory,
    specs: Sequence[EpisodeSpec],
    settings: FastCheckSettings = FAST_CHECK,
    cache: ScreenCache | None = None,
) -> FastCheckReport:
    """Run the checks in order; stop at the first group that fails (no flight of weights
    that failed a structural check)."""
    report = FastCheckReport()
    t0 = time.perf_counter()
    report.checks += [losses_check(loss_per_epoch), weights_check(candidate)]
    if candidate.cfg != flying.cfg:
        report.checks.append(GateCheck("architecture", False, "differs from the flying net"))
    else:
        report.checks.append(GateCheck("architecture", True, "same config as the flying net"))
        report.checks.append(_encoder_check(candidate, flying))
    if report.passed:
        heads, figures = _head_checks(candidate, parent, states, settings)
        report.checks += heads
        report.figures |= figures
    report.seconds["static"] = round(time.perf_counter() - t0, 4)
    if not report.passed:
        return report
    t1 = time.perf_counter()
    cache = cache if cache is not None else ScreenCache()
    reference = cache.reference(env_factory, parent, parent_sha256, specs, settings)
    report.seconds["screen_parent"] = round(time.perf_counter() - t1, 4)
    t2 = time.perf_counter()
    flown = fly_screen(env_factory, candidate, specs, settings)
    check, figures = _screen_check(flown, reference, settings)
    report.checks.append(check)
    report.figures |= figures
    report.seconds["screen_candidate"] = round(time.perf_counter() - t2, 4)
    return report
