"""Rigs: what one flight runs on, assembled in one place per kind of rig.

A rig is the loop's four parts that are not the policy: where frames come from, what
moves, how a frame becomes a water mask, and who settles a proposal. ``sim_rig`` builds
the simulated river (one ``SimVehicle`` is frames and vehicle, ground-truth segmentation
unless told otherwise); ``link_rig`` a MAVLink vehicle opened by
``core.vehicle.open_vehicle`` (its frames and vehicle, the segmenter given). ``Rig.loop``
puts the policy on top and gives the one ``StepLoop``; whoever flies (the console's
sorties, the evaluations, pretraining's collection, the benchmarks) builds a rig and
asks it for the loop instead of wiring the parts by hand, or flies a whole episode
with ``core.runner.episode.fly_episode``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from core.model import RiverNet
from core.runner.interfaces import Decider, FrameSource, Segmenter, StepSink, Vehicle
from core.runner.loop import StepLoop
from core.runner.observers import LoopObserver
from core.runner.policy_slot import PolicySlot
from core.runner.segmenters import GroundTruthSegmenter
from core.runner.sim_vehicle import SimVehicle
from core.runner.types import Frame
from core.sim import InitialCondition, RiverEnv

if TYPE_CHECKING:  # core.vehicle imports core.runner: no import at run time
    from core.vehicle.link import VehicleLink

DeciderFactory = Callable[[RiverEnv], Decider]


@dataclass
class Rig:
    """Frames, vehicle, segmenter and decider of one flight; ``loop`` adds the policy.

    ``first_frame`` is the frame of a vehicle that was just reset (the simulator); None
    when the loop must read its first frame itself once the flight starts (a vehicle
    that is not yet in the air). ``sim`` is the simulated vehicle when the rig is one,
    ``ic_seed`` the seed of its random start when it was given one.
    """

    frames: FrameSource
    vehicle: Vehicle
    segmenter: Segmenter
    decider: Decider
    first_frame: Frame | None = None
    sim: SimVehicle | None = None
    ic_seed: int | None = None

    @property
    def env(self) -> RiverEnv | None:
        """The simulator behind the rig, when there is one."""
        return self.sim.env if self.sim is not None else None

    def loop(
        self,
        policy: PolicySlot | RiverNet,
        *,
        sink: StepSink | None = None,
        observers: Sequence[LoopObserver] = (),
        greedy: bool = False,
        seed: int = 0,
    ) -> StepLoop:
        """The step loop over this rig (not started: ``loop.start(rig.first_frame)``)."""
        slot = policy if isinstance(policy, PolicySlot) else PolicySlot(policy)
        return StepLoop(
            frames=self.frames,
            segmenter=self.segmenter,
            policy=slot,
            decider=self.decider,
            vehicle=self.vehicle,
            sink=sink,
            observers=list(observers),
            greedy=greedy,
            seed=seed,
        )


def sim_rig(
    env: RiverEnv,
    decider: Decider | DeciderFactory,
    *,
    ic_seed: int | None = None,
    ic: InitialCondition | None = None,
    reset_seed: int | None = None,
    segmenter: Segmenter | None = None,
    display_size: tuple[int, int] | None = None,
) -> Rig:
    """The simulated river ``env``, reset to a seeded random IC or to ``ic``.

    ``decider`` is a decider or a factory given the env (the scripted overseer plans on
    the simulator's own state). ``reset_seed`` (only with ``ic``) seeds that reset.
    """
    vehicle = SimVehicle(env, display_size=display_size)
    first = vehicle.start(ic_seed=ic_seed, ic=ic, reset_seed=reset_seed)
    chosen = decider if isinstance(decider, Decider) else decider(env)
    return Rig(
        frames=vehicle,
        vehicle=vehicle,
        segmenter=segmenter if segmenter is not None else GroundTruthSegmenter(),
        decider=chosen,
        first_frame=first,
        sim=vehicle,
        ic_seed=ic_seed,
    )


def link_rig(link: VehicleLink, decider: Decider, segmenter: Segmenter) -> Rig:
    """A MAVLink vehicle and its frames; the first frame is read once the flight starts."""
    return Rig(frames=link.frames, vehicle=link.vehicle, segmenter=segmenter, decider=decider)
