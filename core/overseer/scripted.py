"""A scripted, conservative overseer: the paper's intervention policy as code.

It stands in for a human in benchmarks and tests. Like the paper's overseer it lets the
agent's proposal through unless (a) the proposal leads to a safety ending (corridor,
altitude band, heading limit, bridge collision) within a short lookahead, or (b) there
is clear inefficiency: no new river segment for ``inefficiency_window`` steps while the
drone sways (alternating yaw or lateral commands) or stalls (no forward motion). Its
override is the best safe action of a short-horizon search over the 81 actions, and it
gives COACH's evaluative label on every step. With ``mistake_rate`` > 0 it sometimes
misses a needed intervention or overrides with a random action, for studying
imperfect overseers. Every random draw comes from its own seeded generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Literal

import numpy as np

from core.actions import (
    LONGITUDINAL,
    N_JOINT_ACTIONS,
    NOOP,
    NOOP_INDEX,
    Action,
    ActionSwitches,
    action_to_index,
    distinct_motions,
    effective_action,
    index_to_action,
    validate_action,
)
from core.buffer import HitlStep
from core.end_reasons import EndReason
from core.overseer.lookahead import EnvLookahead, KinematicLookahead, Lookahead, Outcome
from core.sim import RiverEnv, SimSnapshot

YAW = 1
LATERAL = 3
FORWARD_INDEX = 0
FORWARD: Action = (NOOP_INDEX, NOOP_INDEX, FORWARD_INDEX, NOOP_INDEX)

# Search scores: an unsafe sequence ranks below every safe one whatever it gains, and
# among unsafe ones the later the ending the better; an Idle ending is bad but not
# dangerous, so it sits between the two.
_UNSAFE_SCORE = -1_000.0
_IDLE_PENALTY = 10.0


class OverseerConfigError(ValueError):
    """A scripted-overseer setting that cannot be used."""


@dataclass(frozen=True)
class OverseerConfig:
    """How cautious, how far-sighted and how reliable the scripted overseer is."""

    # Safety check: the proposal, then `continuation` until `lookahead_steps` steps.
    lookahead_steps: int = 3
    continuation: Literal["repeat", "hold", "forward"] = "repeat"
    # Inefficiency: no new segment for this many steps while swaying or stalling.
    inefficiency_window: int = 10
    sway_min_reversals: int = 2
    # Override search: first action, then one action held for the rest of the horizon.
    search_horizon: int = 6
    progress_weight: float = 1.0  # per segment length of downstream progress
    margin_weight: float = 1.0  # safety margin in [0, 1] of the horizon's last pose
    # COACH evaluative label on approved steps (intervened steps get -1), as in the paper.
    zeta: float = 0.1
    # Imperfect overseer: on a needed intervention, with this probability, a mistake.
    mistake_rate: float = 0.0
    mistake_kind: Literal["miss", "random", "either"] = "either"
    lookahead_model: Literal["kinematic", "env"] = "kinematic"

    def __post_init__(self) -> None:
        for name in ("lookahead_steps", "inefficiency_window", "search_horizon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise OverseerConfigError(f"{name} must be a positive int, got {v!r}")
        if isinstance(self.sway_min_reversals, bool) or self.sway_min_reversals < 1:
            raise OverseerConfigError(
                f"sway_min_reversals must be a positive int, got {self.sway_min_reversals!r}"
            )
        if self.continuation not in ("repeat", "hold", "forward"):
            raise OverseerConfigError(
                f"continuation must be 'repeat', 'hold' or 'forward', got {self.continuation!r}"
            )
        if self.mistake_kind not in ("miss", "random", "either"):
            raise OverseerConfigError(
                f"mistake_kind must be 'miss', 'random' or 'either', got {self.mistake_kind!r}"
            )
        if self.lookahead_model not in ("kinematic", "env"):
            raise OverseerConfigError(
                f"lookahead_model must be 'kinematic' or 'env', got {self.lookahead_model!r}"
            )
        if not 0.0 <= float(self.mistake_rate) <= 1.0:
            raise OverseerConfigError(f"mistake_rate must be in [0, 1], got {self.mistake_rate}")
        for name in ("progress_weight", "margin_weight", "zeta"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise OverseerConfigError(f"{name} must be finite, got {v}")


@dataclass(frozen=True)
class OverseerDecision:
    """The overseer's answer to one proposal."""

    intervene: bool  # m_t
    human_action: Action | None  # a^h (canonical), None when approved
    label: float  # COACH evaluative label f_t
    reason: str  # why: 'approve', 'unsafe:<EndReason>', 'inefficient:<sway|stall>', ...
    needed: bool = False  # a correct overseer would have intervened (mistakes included)


def canonical_candidates(switches: ActionSwitches) -> list[Action]:
    """The distinct motions among the 81 actions, each as its canonical representative
    (``core.actions.distinct_motions``): the overseer's candidate overrides."""
    return distinct_motions(switches)


class ScriptedOverseer:
    """Conservative scripted overseer; deterministic given its ``seed``."""

    def __init__(
        self, config: OverseerConfig | None = None, seed: int = 0, *, record_labels: bool = False
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise OverseerConfigError(f"seed must be a non-negative int, got {seed!r}")
        self.config = config or OverseerConfig()
        # With ``record_labels``, ``decide`` also keeps the overseer's own best action at
        # every decided state (``best_action``, no random draw): the targets of behaviour
        # cloning of the overseer. It never changes a decision.
        self.labels: list[Action] | None = [] if record_labels else None
        self._searched: Action | None = None  # best action of the last search in ``decide``
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._candidates: dict[ActionSwitches, list[Action]] = {}

    def reset(self, seed: int | None = None) -> None:
        """Restart the mistake stream (from ``seed`` if given, else the original seed)."""
        if seed is not None:
            if isinstance(seed, bool) or seed < 0:
                raise OverseerConfigError(f"seed must be a non-negative int, got {seed!r}")
            self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    # ------------------------------------------------------------------ public
    def decide(
        self, env: RiverEnv, agent_action: Sequence[int], history: Sequence[HitlStep] = ()
    ) -> OverseerDecision:
        """Approve or override ``agent_action`` in ``env``'s current state.

        ``history`` holds the episode's decided steps so far (for the sway / stall test).
        The environment is left exactly as it was.
        """
        proposal = validate_action(agent_action)
        cfg = self.config
        self._searched = None
        # Three draws on every call keep the stream aligned with the step count, so the
        # same episode always meets the same mistakes.
        u_mistake, u_kind = self._rng.random(2)
        random_index = int(self._rng.integers(N_JOINT_ACTIONS))
        snapshot = env.snapshot()
        try:
            model = self._model(env, snapshot)
            need, reason, best = self._assess(env, model, proposal, history, snapshot.idle_steps)
            if self.labels is not None:
                # The assessment's own search, when it ran, is the label's (same state).
                label = (
                    self._searched if self._searched is not None else self._search(env, model)[0]
                )
                self.labels.append(label)
        finally:
            env.restore(snapshot)
        if not need or best is None:
            return OverseerDecision(False, None, cfg.zeta, reason, need)
        if u_mistake < cfg.mistake_rate:
            kind = cfg.mistake_kind
            if kind == "either":
                kind = "miss" if u_kind < 0.5 else "random"
            if kind == "miss":
                return OverseerDecision(False, None, cfg.zeta, f"mistake:miss({reason})", True)
            wrong = effective_action(index_to_action(random_index), env.config.switches)
            return OverseerDecision(True, wrong, -1.0, f"mistake:random({reason})", True)
        return OverseerDecision(True, best, -1.0, reason, True)

    def best_action(self, env: RiverEnv) -> Action:
        """The override the overseer would give now (best safe action of its search).

        Flying this at every step is "the scripted overseer flying alone". The
        environment is left exactly as it was.
        """
        snapshot = env.snapshot()
        try:
            model = self._model(env, snapshot)
            best, _ = self._search(env, model)
        finally:
            env.restore(snapshot)
        return best

    # ---------------------------------------------------------------- internals
    def _model(self, env: RiverEnv, snapshot: SimSnapshot) -> Lookahead:
        if self.config.lookahead_model == "env":
            return EnvLookahead(env, snapshot)
        return KinematicLookahead(env, snapshot)

    def _candidates_for(self, switches: ActionSwitches) -> list[Action]:
        if switches not in self._candidates:
            self._candidates[switches] = canonical_candidates(switches)
        return self._candidates[switches]

    def _safety_check(self, model: Lookahead, action: Action) -> Outcome:
        cfg = self.config
        follow = {"repeat": action, "hold": NOOP, "forward": FORWARD}[cfg.continuation]
        return model.simulate([action] + [follow] * (cfg.lookahead_steps - 1))

    def _assess(
        self,
        env: RiverEnv,
        model: Lookahead,
        proposal: Action,
        history: Sequence[HitlStep],
        idle_steps: int,
    ) -> tuple[bool, str, Action | None]:
        switches = env.config.switches
        check = self._safety_check(model, proposal)
        if check.unsafe:
            best, _ = self._search(env, model)
            if effective_action(best, switches) == effective_action(proposal, switches):
                # Nothing safer exists; overriding with the same motion would be noise.
                return False, f"unsafe-unavoidable:{check.end_reason}", None
            return True, f"unsafe:{check.end_reason}", best
        pattern = self._inefficiency(history, idle_steps, switches)
        if pattern is None:
            return False, "approve", None
        best, scores = self._search(env, model)
        eff = effective_action(proposal, switches)
        if eff == effective_action(best, switches) or scores[eff] >= scores[best] - 1e-9:
            return False, f"approve({pattern}, proposal is as good)", None
        return True, f"inefficient:{pattern}", best

    def _inefficiency(
        self, history: Sequence[HitlStep], idle_steps: int, switches: ActionSwitches
    ) -> str | None:
        n = self.config.inefficiency_window
        if idle_steps < n or len(history) < n:
            return None
        window = [effective_action(s.executed_action, switches) for s in history[-n:]]
        reversals = max(
            _reversals([a[YAW] for a in window]), _reversals([a[LATERAL] for a in window])
        )
        if reversals >= self.config.sway_min_reversals:
            return "sway"
        if not any(a[LONGITUDINAL] == FORWARD_INDEX for a in window):
            return "stall"
        return None

    def _search(self, env: RiverEnv, model: Lookahead) -> tuple[Action, dict[Action, float]]:
        """Best first action (canonical) and the score of every candidate.

        A candidate's score is the best over continuations (one candidate held for the
        rest of the horizon) of: new segments + progress + margin, unsafe sequences far
        below. Candidates failing the safety check rank below all that pass it; ties go
        to the lowest action index.
        """
        cfg = self.config
        cands = self._candidates_for(env.config.switches)
        seg_len = env.config.segment_length_m
        scores: dict[Action, float] = {}
        safe: dict[Action, bool] = {}
        for first in cands:
            best = -np.inf
            for follow in cands:
                out = model.simulate([first] + [follow] * (cfg.search_horizon - 1))
                best = max(best, self._score(out, seg_len))
            scores[first] = best
            safe[first] = not self._safety_check(model, first).unsafe
        ranked = sorted(cands, key=lambda a: (not safe[a], -scores[a], action_to_index(a)))
        self._searched = ranked[0]
        return ranked[0], scores

    def _score(self, out: Outcome, segment_length_m: float) -> float:
        cfg = self.config
        if out.unsafe:
            return _UNSAFE_SCORE + out.steps
        score = (
            out.gained
            + cfg.progress_weight * out.progress_m / segment_length_m
            + cfg.margin_weight * out.margin
        )
        if out.end_reason is EndReason.IDLE:
            score -= _IDLE_PENALTY
        return score


def _reversals(indices: Sequence[int]) -> int:
    """How often a branch flips between its two directions (no-ops skipped)."""
    signs = [v for v in indices if v != NOOP_INDEX]
    return sum(1 for a, b in pairwise(signs) if a != b)
