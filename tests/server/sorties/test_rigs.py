"""The simulator's rig builder: the spec's river reset to its IC, decided by the gate, or
in auto mode by the scripted overseer seeded with the sortie's id (the MAVLink builder
flies in tests/server/test_mavlink_sortie.py, behind a real MAVLink link)."""

from __future__ import annotations

import numpy as np

from core.runner import DecisionGate, GateMode, GroundTruthSegmenter, ScriptedDecider, SimVehicle
from core.sim import RiverConfig, RiverEnv
from server.sorties.rigs import SimRigBuilder
from server.sorties.run import SortieSpec


def spec(mode: GateMode) -> SortieSpec:
    return SortieSpec(
        preset="easy",
        river_seed=5,
        ic_seed=2,
        mode=mode,
        veto_window_s=1.0,
        decision_timeout_s=5.0,
        step_hz=10.0,
    )


def test_auto_mode_is_flown_by_the_scripted_overseer_seeded_with_the_sortie():
    builder = SimRigBuilder(spec(GateMode.AUTO), gate=None)
    assert isinstance(builder.segmenter, GroundTruthSegmenter) and builder.flight is None
    rig = builder.build(41)
    assert isinstance(rig.decider, ScriptedDecider)
    assert rig.decider.overseer.seed == 41 and rig.decider.env is builder.env is rig.env
    assert rig.segmenter is builder.segmenter and rig.frames is rig.vehicle is rig.sim


def test_the_river_is_the_specs_reset_to_its_initial_condition():
    rig = SimRigBuilder(spec(GateMode.AUTO), gate=None).build(41)
    same = SimVehicle(RiverEnv(RiverConfig(preset="easy", river_seed=5))).start(ic_seed=2)
    other = SimVehicle(RiverEnv(RiverConfig(preset="easy", river_seed=5))).start(ic_seed=3)
    assert rig.first_frame is not None and rig.first_frame.truth_mask is not None
    assert same.truth_mask is not None and other.truth_mask is not None
    assert np.array_equal(rig.first_frame.truth_mask, same.truth_mask)
    assert not np.array_equal(rig.first_frame.truth_mask, other.truth_mask)


def test_gate_and_veto_modes_are_decided_by_the_gate():
    for mode in (GateMode.GATE, GateMode.VETO):
        gate = DecisionGate(mode, decision_timeout_s=5.0, veto_window_s=1.0)
        rig = SimRigBuilder(spec(mode), gate).build(7)
        assert rig.decider is gate and rig.first_frame is not None
