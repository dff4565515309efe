"""Pilots: deciders that fly in the policy's place (not overseers, not the policy).

A pilot overrides every proposal with its own action, so its flight goes through the
same loop (frames, segmentation, record, execution) as any other; the proposals are
recorded as a^a but never fly. None of its overrides is an intervention (origin AUTO:
nobody oversees; ``Decision.overseer_intervened``), so an episode a pilot flew reports
0 interventions, as a controller flying alone does.

- ``overseer_alone``: the scripted overseer's search picks every action (its ceiling);
- ``uniform_random_pilot``: one uniform draw over the 81 joint actions per step (the
  evaluations' random controller);
- ``branchwise_random_pilot``: one uniform draw per branch per step (``spar sim``'s);
- ``scripted_pilot``: the river-centring ``core.sim.scripted_pilot.ScriptedPilot``.

A pilot's flight still needs a network to propose: ``stand_in_policy`` is one no flight
depends on.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import torch

from core.actions import Action, all_actions, validate_action
from core.model import RiverNet
from core.overseer.scripted import ScriptedOverseer
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, DecisionOrigin
from core.sim import RiverEnv
from core.sim.scripted_pilot import ScriptedPilot

Choose = Callable[[DecisionRequest], Action]


class Pilot:
    """Flies every step with ``choose(request)``'s action; ``name`` says which pilot."""

    def __init__(self, name: str, choose: Choose) -> None:
        self.name = name
        self.choose = choose

    def decide(self, request: DecisionRequest) -> Decision:
        """The pilot's action replaces the proposal (never holds)."""
        return Decision(
            origin=DecisionOrigin.AUTO, human_action=self.choose(request), reason=self.name
        )


def overseer_alone(overseer: ScriptedOverseer) -> Callable[[RiverEnv], Pilot]:
    """A factory for ``sim_rig``: the overseer's best action on the env at every step (it
    plans on the simulator's own state)."""

    def make(env: RiverEnv) -> Pilot:
        return Pilot("overseer-alone", lambda _request: overseer.best_action(env))

    return make


def uniform_random_pilot(rng: np.random.Generator) -> Pilot:
    """One of the 81 joint actions, uniformly (one ``rng.integers(81)`` per step)."""
    actions = all_actions()
    return Pilot("random", lambda _request: actions[int(rng.integers(len(actions)))])


def branchwise_random_pilot(rng: np.random.Generator) -> Pilot:
    """Each branch's choice uniformly (one ``rng.integers(0, 3, size=4)`` per step)."""
    return Pilot("random", lambda _request: validate_action(rng.integers(0, 3, size=4)))


def scripted_pilot(pilot: ScriptedPilot | None = None) -> Pilot:
    """The river-centring controller on the loop's patch grid (a fresh one by default)."""
    controller = pilot if pilot is not None else ScriptedPilot()
    return Pilot("scripted", lambda request: controller.act(request.obs))


STAND_IN_SEED = 0


@lru_cache(maxsize=1)
def stand_in_policy() -> RiverNet:
    """An untrained network (fixed seed) to propose on a pilot's flight.

    The loop records a proposal at every step; a pilot overrides it, so what this
    network proposes never flies. It is built without touching torch's global random
    state, so building it changes no other stream; built once per process, read-only.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(STAND_IN_SEED)
        net = RiverNet()
    net.eval()
    return net
