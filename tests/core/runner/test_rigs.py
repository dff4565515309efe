"""Rigs assemble the loop's parts: the simulated river flies like a hand-wired loop."""

from __future__ import annotations

from core.model import RiverNet
from core.overseer.scripted import ScriptedOverseer
from core.runner import GroundTruthSegmenter, PolicySlot, ScriptedDecider, StepLoop, Unreviewed
from core.runner.rigs import sim_rig
from core.runner.sim_vehicle import SimVehicle
from core.sim import RiverConfig, RiverEnv


def _env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="easy", river_seed=3, max_steps=40))


def test_sim_rig_flies_the_same_steps_as_a_hand_wired_loop(novice: RiverNet) -> None:
    env = _env()
    vehicle = SimVehicle(env)
    frame = vehicle.start(ic_seed=5)
    by_hand = StepLoop(
        vehicle,
        GroundTruthSegmenter(),
        PolicySlot(novice),
        ScriptedDecider(ScriptedOverseer(seed=1), env),
        vehicle,
        seed=9,
    )
    by_hand.start(frame)
    expected = [(s.agent_action, s.executed_action) for s in by_hand.run()]

    rig = sim_rig(_env(), lambda e: ScriptedDecider(ScriptedOverseer(seed=1), e), ic_seed=5)
    loop = rig.loop(novice, seed=9)
    loop.start(rig.first_frame)
    got = [(s.agent_action, s.executed_action) for s in loop.run()]
    assert got == expected
    assert rig.sim is not None and rig.env is rig.sim.env


def test_sim_rig_takes_a_decider_or_a_factory(novice: RiverNet) -> None:
    plain = sim_rig(_env(), Unreviewed(), ic_seed=0)
    assert isinstance(plain.decider, Unreviewed)
    made = sim_rig(_env(), lambda e: ScriptedDecider(ScriptedOverseer(seed=0), e), ic_seed=0)
    assert isinstance(made.decider, ScriptedDecider)
    assert made.decider.env is made.env
