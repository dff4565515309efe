"""Flying one episode, and what it gives: ``fly_episode`` and ``Episode``.

``fly_episode`` is the one name for flying an episode through the one loop: it asks the
rig for its ``StepLoop``, starts it on the rig's first frame, runs it to the end (or for
``max_steps`` steps), makes sure the observers heard ``on_end``, and returns the
``Episode``. Every evaluation, the paper's protocol and the watched demo flights call it
with a rig from ``core.runner.rigs``; who decides each step is the rig's decider (the
scripted overseer, nobody, or a pilot of ``core.runner.pilots``).

The paper's data protocol (Experiments) is such an episode with the scripted overseer
as decider: the policy proposes a^a ~ pi(.|s), the overseer approves or overrides, the
executed action a^e is stepped and fed back to the GRU as the previous action, and every
step lands in a ``HitlStep``. The terminal transition of an unhandled safety violation
(the overseer did not intervene on it) is kept for the record but marked ``excluded``,
as the paper leaves it out of retraining.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from core.buffer import HitlStep
from core.end_reasons import EndReason
from core.model import RiverNet
from core.runner.interfaces import StepSink
from core.runner.loop import StepLoop
from core.runner.observers import LoopObserver
from core.runner.policy_slot import PolicySlot
from core.runner.rigs import Rig


@dataclass(frozen=True)
class Episode:
    """One flown episode: its totals, its decided steps and the observation it ended in.

    ``river_seed`` and the coverage figures are the simulator's (a vehicle that reports
    none gives None and zeros); ``ic_seed`` is the seed of the random start, None for a
    given one. ``interventions`` counts the overseer's overrides (a pilot's actions are
    not interventions); ``end_reason`` is None for an episode stopped before its end.
    ``history`` and ``final_obs`` are the record; an evaluation that keeps only the
    totals drops them with ``without_record()`` (a few hundred KB per episode).
    """

    river_seed: int | None
    ic_seed: int | None
    steps: int
    total_reward: float
    segments_covered: int
    n_segments: int
    coverage: float  # fraction of the river's segments entered during the episode
    interventions: int
    end_reason: EndReason | None
    history: tuple[HitlStep, ...] = field(default=(), compare=False, repr=False)
    final_obs: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def intervention_rate(self) -> float:
        """Fraction of steps the overseer overrode."""
        return self.interventions / self.steps if self.steps else 0.0

    @property
    def ended_unsafely(self) -> bool:
        """The episode ended by a safety violation."""
        return self.end_reason is not None and self.end_reason.is_safety_violation

    def without_record(self) -> Episode:
        """The totals alone (no decided steps, no final observation)."""
        return replace(self, history=(), final_obs=None)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready totals (the record is not part of it)."""
        return {
            "river_seed": self.river_seed,
            "ic_seed": self.ic_seed,
            "steps": self.steps,
            "total_reward": self.total_reward,
            "segments_covered": self.segments_covered,
            "n_segments": self.n_segments,
            "coverage": self.coverage,
            "interventions": self.interventions,
            "intervention_rate": self.intervention_rate,
            "end_reason": str(self.end_reason) if self.end_reason is not None else None,
        }


def fly_episode(
    rig: Rig,
    policy: PolicySlot | RiverNet,
    *,
    observers: Sequence[LoopObserver] = (),
    sink: StepSink | None = None,
    greedy: bool = False,
    seed: int = 0,
    max_steps: int | None = None,
) -> Episode:
    """Fly ``policy`` on ``rig`` until the episode ends (or ``max_steps`` steps are decided).

    ``seed`` seeds the policy's sampling; a decider draws from its own streams.
    Observers run on this thread between stages: an ``on_step`` that loads new weights
    in place into the flown net (``load_state_dict``) has them propose from the next
    step on, with the GRU state carried over. A run cut short by ``max_steps`` ends the
    loop with ``on_end("stopped after N steps")``.
    """
    loop = rig.loop(policy, sink=sink, observers=observers, greedy=greedy, seed=seed)
    loop.start(rig.first_frame)
    loop.run(max_steps)
    loop.end(f"stopped after {loop.t} steps")  # the loop told its observers if it ended
    return episode_of(rig, loop)


def episode_of(rig: Rig, loop: StepLoop) -> Episode:
    """The ``Episode`` a loop over ``rig`` has flown so far."""
    if loop.last_execution is not None:
        info = loop.last_execution.info
    else:
        info = rig.sim.info if rig.sim is not None else {}
    end = loop.last_execution.end_reason if loop.done and loop.last_execution else None
    env = rig.env
    return Episode(
        river_seed=env.config.river_seed if env is not None else None,
        ic_seed=rig.ic_seed,
        steps=len(loop.history),
        total_reward=float(sum(s.true_reward or 0.0 for s in loop.history)),
        segments_covered=int(info.get("segments_covered", 0)),
        n_segments=int(info.get("n_segments", 0)),
        coverage=float(info.get("coverage", 0.0)),
        interventions=loop.interventions,
        end_reason=end,
        history=tuple(loop.history),
        final_obs=loop.final_obs,
    )
