"""Per-vehicle rig builders of the live sorties: the built-in simulated river, a MAVLink vehicle.

A sortie's rig is built in two stages around the moment the store opens the sortie. Before
it, the builder is made: the simulator's river is generated, a MAVLink vehicle's link is
opened (the drone stays on the ground), so that a refused or failed connection stores no
sortie, and the segmenter is known (the sortie's config names it). Once the sortie has its
id, ``build`` gives the rig (``core.runner.rigs``): the simulator reset to the sortie's
initial condition, decided by the gate or by the scripted overseer seeded with the sortie's
id; the MAVLink vehicle decided by the gate inside its failsafe guard, whose events then
name the sortie. ``abandon`` lets go of what was opened when the sortie could not be.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from core.overseer.scripted import ScriptedOverseer
from core.perception.water_segmenter import WaterSegmenterParams
from core.runner import DecisionGate, GroundTruthSegmenter, ScriptedDecider
from core.runner.interfaces import Decider, Segmenter
from core.runner.rigs import Rig, link_rig, sim_rig
from core.sim import RiverConfig, RiverEnv
from core.vehicle import FailsafeEvent
from server.sorties.run import SortieSpec
from server.sorties.vehicles import MavlinkFlight, MavlinkSettings, open_flight

FailsafeSink = Callable[[int | None, FailsafeEvent], None]  # sortie id (None: not yet), event


class RigBuilder(Protocol):
    """One sortie's rig, prepared before the sortie is stored and built once it is."""

    @property
    def segmenter(self) -> Segmenter:
        """How the rig's frames become water masks (stored in the sortie's config)."""
        ...

    @property
    def env(self) -> RiverEnv | None:
        """The simulated river the vehicle flies, if it flies one (the map draws it)."""
        ...

    @property
    def flight(self) -> MavlinkFlight | None:
        """The MAVLink vehicle's link, guard and watchdog (None on the simulator)."""
        ...

    def build(self, sortie_id: int) -> Rig:
        """The rig of sortie ``sortie_id``, ready for ``Rig.loop``."""
        ...

    def abandon(self) -> None:
        """The sortie could not be stored: release what was opened for it."""
        ...


class SimRigBuilder:
    """The built-in simulator: the spec's river, reset to the spec's IC. Without a gate
    (auto mode) the scripted overseer decides, seeded with the sortie's id."""

    def __init__(self, spec: SortieSpec, gate: DecisionGate | None) -> None:
        self.spec = spec
        self.gate = gate
        self._env = RiverEnv(RiverConfig(preset=spec.preset, river_seed=spec.river_seed))
        self._segmenter = GroundTruthSegmenter()

    @property
    def segmenter(self) -> Segmenter:
        return self._segmenter

    @property
    def env(self) -> RiverEnv | None:
        return self._env

    @property
    def flight(self) -> MavlinkFlight | None:
        return None

    def build(self, sortie_id: int) -> Rig:
        gate = self.gate

        def scripted(env: RiverEnv) -> Decider:
            # The scripted overseer plans on the simulator's own state.
            return ScriptedDecider(ScriptedOverseer(seed=sortie_id), env)

        decider = gate if gate is not None else scripted
        return sim_rig(self._env, decider, ic_seed=self.spec.ic_seed, segmenter=self._segmenter)

    def abandon(self) -> None:
        """Nothing was opened: the river is only memory."""


class MavlinkRigBuilder:
    """A MAVLink vehicle (a real autopilot, or the MAVLink simulator in process): its link
    is opened now, on the ground, with ``gate`` wrapped in the failsafes; ``on_failsafe``
    is told every trip, with the sortie's id once it has one."""

    def __init__(
        self,
        settings: MavlinkSettings,
        spec: SortieSpec,
        gate: DecisionGate,
        *,
        segmenter_params: WaterSegmenterParams,
        on_failsafe: FailsafeSink,
    ) -> None:
        self._sortie_id: int | None = None
        self._flight = open_flight(
            settings,
            gate=gate,
            preset=spec.preset,
            river_seed=spec.river_seed,
            ic_seed=spec.ic_seed,
            segmenter_params=segmenter_params,
            on_event=lambda event: on_failsafe(self._sortie_id, event),
        )

    @property
    def segmenter(self) -> Segmenter:
        return self._flight.segmenter

    @property
    def env(self) -> RiverEnv | None:
        sim = self._flight.link.sim
        return sim.env if sim is not None else None

    @property
    def flight(self) -> MavlinkFlight | None:
        return self._flight

    def build(self, sortie_id: int) -> Rig:
        """The vehicle's rig; it has no first frame: the loop reads it once the sortie
        starts, in the air."""
        self._sortie_id = sortie_id
        return link_rig(self._flight.link, self._flight.guard, self._flight.segmenter)

    def abandon(self) -> None:
        """Airborne for nothing (or about to be): bring it down and disconnect."""
        self._flight.close()
