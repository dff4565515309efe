"""The HITL buffer: one record per decided step, grouped by episode.

This type is the contract between the runner (which fills it live), the store (which
rebuilds it from recorded sorties, relabels applied) and the learning core (which
retrains on it). Field names follow the paper: ``s``, ``a^a``, ``a^h``, ``a^e``, ``m``,
``f``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from core.actions import Action, validate_action
from core.end_reasons import EndReason
from core.perception.patchify import GRID

OBS_BITS = GRID * GRID  # 256


class BufferError(ValueError):
    """A step or an episode that breaks the buffer's invariants."""


@dataclass(frozen=True)
class HitlStep:
    """One decided step: the proposal, the overseer's answer and what was executed."""

    obs: np.ndarray  # (256,) uint8 0/1 patch grid, row-major over the 16x16 grid
    agent_action: Action  # a^a, proposed by the policy
    human_action: Action | None  # a^h, the override; None when the overseer approved
    executed_action: Action  # a^e = a^h if m else a^a
    intervened: bool  # m_t
    label: float = 0.0  # evaluative label f_t (COACH); 0 = neutral / not given
    agent_logp: float = 0.0  # log pi(a^a | s) under the proposing checkpoint
    true_reward: float | None = None  # known only in simulation
    done: bool = False
    end_reason: EndReason | None = None
    # A step kept for the record but left out of retraining (an unhandled safety
    # violation's terminal transition, or an annotator's exclusion).
    excluded: bool = False
    # The decision (a^h, m, f, exclusion) was revised by an annotator after the flight.
    # a^e stays what was actually flown (the observations that follow came from it), so
    # the executed-action rule below binds only decisions taken live.
    relabelled: bool = False
    # An answered query (``core.queries``): the overseer, not shown the proposal, chose
    # the motion a^h, and it flew. A label like an intervention, but m_t = 0: nothing was
    # overridden. ``query_probability`` is the rule's inclusion probability of the step.
    demonstrated: bool = False
    query_probability: float = 1.0

    def __post_init__(self) -> None:
        obs = np.asarray(self.obs)
        if obs.shape != (OBS_BITS,):
            raise BufferError(f"obs must have shape ({OBS_BITS},), got {obs.shape}")
        if obs.size and (obs.min() < 0 or obs.max() > 1):
            raise BufferError("obs must hold 0/1 patch bits")
        # Always a copy: a runner may reuse its observation array for the next step.
        object.__setattr__(self, "obs", obs.astype(np.uint8))
        object.__setattr__(self, "agent_action", validate_action(self.agent_action))
        object.__setattr__(self, "executed_action", validate_action(self.executed_action))
        if self.human_action is not None:
            object.__setattr__(self, "human_action", validate_action(self.human_action))
        if self.intervened and self.human_action is None:
            raise BufferError("an intervened step needs the human action")
        if self.demonstrated:
            if self.intervened:
                raise BufferError("a step is an answered query or an intervention, not both")
            if self.human_action is None:
                raise BufferError("an answered query needs the demonstrated action")
        if not 0.0 < float(self.query_probability) <= 1.0:
            raise BufferError(
                f"query_probability must be in (0, 1], got {self.query_probability!r}"
            )
        if not self.relabelled:
            flew_human = self.intervened or self.demonstrated
            if flew_human and self.executed_action != self.human_action:
                raise BufferError(
                    "on an intervened or demonstrated step the executed action is the human's"
                )
            if not flew_human and self.executed_action != self.agent_action:
                raise BufferError("on an approved step the executed action is the agent's")
        if self.end_reason is not None and not isinstance(self.end_reason, EndReason):
            object.__setattr__(self, "end_reason", EndReason(self.end_reason))

    @property
    def is_label(self) -> bool:
        """A label of the overseer's own motion: an intervention or an answered query."""
        return self.intervened or self.demonstrated

    @property
    def label_weight(self) -> float:
        """The label's importance weight: 1 / inclusion probability for an answered query
        (so a learner sees the states in the proportions they were flown), 1 for an
        intervention, 0 for a step that is no label."""
        if self.demonstrated:
            return 1.0 / float(self.query_probability)
        return 1.0 if self.intervened else 0.0

    @property
    def is_preference(self) -> bool:
        """Member of D_pref (Eq. pref_dataset): intervened and a^h != a^a."""
        return self.intervened and self.human_action != self.agent_action


@dataclass
class HitlBuffer:
    """The cumulative buffer D: a list of episodes, each a list of steps in time order."""

    episodes: list[list[HitlStep]] = field(default_factory=list)

    def append_episode(self, steps: Sequence[HitlStep]) -> None:
        """Add one finished episode; an empty episode is refused."""
        if not steps:
            raise BufferError("an episode needs at least one step")
        self.episodes.append(list(steps))

    def steps(self) -> Iterator[HitlStep]:
        for episode in self.episodes:
            yield from episode

    @property
    def n_steps(self) -> int:
        return sum(len(e) for e in self.episodes)

    @property
    def n_interventions(self) -> int:
        return sum(s.intervened for s in self.steps())

    @property
    def n_preferences(self) -> int:
        return sum(s.is_preference for s in self.steps())

    @property
    def n_demonstrations(self) -> int:
        return sum(s.demonstrated for s in self.steps())

    @property
    def n_labels(self) -> int:
        """Interventions plus answered queries."""
        return sum(s.is_label for s in self.steps())

    @property
    def intervention_rate(self) -> float:
        n = self.n_steps
        return self.n_interventions / n if n else 0.0

    def prefix(self, n_episodes: int) -> HitlBuffer:
        """The buffer as it stood after its first ``n_episodes`` episodes."""
        return HitlBuffer([list(e) for e in self.episodes[:n_episodes]])
