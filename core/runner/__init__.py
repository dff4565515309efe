"""The one step loop and its parts (ARCHITECTURE.md, "Data flow of one step").

``StepLoop`` flies an episode: frame -> segment -> patchify -> propose -> decide ->
record (durable before the command) -> execute, with a swap point for new weights
between two steps (``PolicySlot``). Frames, segmentation, decisions, the vehicle and the
record are interfaces (``core.runner.interfaces``); the simulator implements frames and
vehicle (``SimVehicle``), the scripted overseer and nobody are deciders here, pilots that
fly in the policy's place are deciders too (``core.runner.pilots``), and the browser's
decision gate is ``DecisionGate``. ``core.runner.rigs`` assembles a flight's parts per
kind of rig; ``fly_episode`` flies one episode and returns its ``Episode``.
"""

from core.runner.deciders import ScriptedDecider, Unreviewed
from core.runner.episode import Episode, fly_episode
from core.runner.gate import CountdownStop, DecisionConflictError, DecisionGate, GateMode
from core.runner.loop import Held, LoopStateError, StepLoop, Stepped, StepRequest
from core.runner.observers import LoopObserver
from core.runner.pilots import Pilot
from core.runner.policy_slot import PolicySlot, SwapRefusedError
from core.runner.querying import Demonstrator, QueryingDecider, with_queries
from core.runner.rigs import Rig, link_rig, sim_rig
from core.runner.segmenters import GroundTruthSegmenter
from core.runner.sim_vehicle import SimVehicle
from core.runner.types import (
    Decision,
    DecisionOrigin,
    Execution,
    Frame,
    Hold,
    LoopStep,
    Proposal,
    VehiclePose,
    hitl_step,
)

__all__ = [
    "CountdownStop",
    "Decision",
    "DecisionConflictError",
    "DecisionGate",
    "DecisionOrigin",
    "Demonstrator",
    "Episode",
    "Execution",
    "Frame",
    "GateMode",
    "GroundTruthSegmenter",
    "Held",
    "Hold",
    "LoopObserver",
    "LoopStateError",
    "LoopStep",
    "Pilot",
    "PolicySlot",
    "Proposal",
    "QueryingDecider",
    "Rig",
    "ScriptedDecider",
    "SimVehicle",
    "StepLoop",
    "StepRequest",
    "Stepped",
    "SwapRefusedError",
    "Unreviewed",
    "VehiclePose",
    "fly_episode",
    "hitl_step",
    "link_rig",
    "sim_rig",
    "with_queries",
]
