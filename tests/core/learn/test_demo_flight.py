"""A watched HITL episode: the observer sees every step and changes nothing."""

from __future__ import annotations

import pytest

from core.learn.demo_flight import (
    AGENT_CAPTION_RGB,
    OVERRIDE_CAPTION_RGB,
    RGB,
    DemoFlight,
    FlightRecorder,
    make_pilot,
    pilot_caption,
    step_caption,
)
from core.model import RiverNet
from core.model.novice import load_novice
from core.overseer import OverseerDecision, ScriptedOverseer
from core.runner import Execution, LoopStep, ScriptedDecider, fly_episode, sim_rig
from core.runner.pilots import stand_in_policy
from core.sim import RiverConfig, RiverEnv


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=70))


def _watched(env: RiverEnv, net: RiverNet, *, record_frames: bool) -> DemoFlight:
    """The novice under the scripted overseer from IC 0, recorded as ``spar sim`` does."""
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=0), env), ic_seed=0)
    assert rig.sim is not None
    recorder = FlightRecorder(rig.sim, record_frames)
    return recorder.flight(fly_episode(rig, net, observers=[recorder], seed=0))


def test_watching_does_not_change_the_episode(env: RiverEnv) -> None:
    net, _ = load_novice()
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=0), env), ic_seed=0)
    episode = fly_episode(rig, net, seed=0)
    plain = episode.history
    flight = _watched(env, net, record_frames=False)
    assert flight.episode == episode
    assert [s.executed_action for s in flight.steps] == [s.executed_action for s in plain]
    assert len(flight.trajectory) == len(plain) + 1  # the reset pose, then one per step
    assert flight.overrides == [s.intervened for s in plain] and any(flight.overrides)


def test_frames_and_captions_say_who_flew(env: RiverEnv) -> None:
    net, _ = load_novice()
    flight = _watched(env, net, record_frames=True)
    assert len(flight.frames) == len(flight.steps) + 1
    assert flight.frames[0].shape == (480, 640, 3)
    k = flight.overrides.index(True)
    override = flight.steps[k]
    info = {
        "effective_action": override.executed_action,
        "end_reason": None,
        "step": k + 1,
        "pose": (0.0, 0.0, 5.0, 0.0),
    }
    decision = OverseerDecision(True, override.human_action, -1.0, "unsafe:Collision")
    text, rgb = step_caption(override, decision, info, 3.0)
    assert text.startswith(f"step {k + 1}  override: ") and "(unsafe: Collision)" in text
    assert rgb == OVERRIDE_CAPTION_RGB
    approved = flight.steps[0]
    info["effective_action"] = approved.executed_action
    text, rgb = step_caption(approved, OverseerDecision(False, None, 0.1, "approve"), info, 0.0)
    assert "agent: " in text and "override" not in text and rgb == AGENT_CAPTION_RGB


def test_a_pilots_captions_say_what_flew_and_no_frame_gets_an_override_border(
    env: RiverEnv,
) -> None:
    captions: list[tuple[str, tuple[int, int, int], bool]] = []

    def keep(step: LoopStep, execution: Execution, total: float) -> tuple[str, RGB, bool]:
        captions.append(pilot_caption(step, execution, total))
        return captions[-1]

    rig = sim_rig(env, make_pilot("scripted", 0), ic_seed=0)
    assert rig.sim is not None
    recorder = FlightRecorder(rig.sim, record_frames=False, caption=keep)
    episode = fly_episode(rig, stand_in_policy(), observers=[recorder])
    assert len(captions) == episode.steps and episode.interventions == 0
    assert captions[0][0].startswith("step 1  ") and "agent" not in captions[0][0]
    assert f"END {episode.end_reason}" in captions[-1][0]
    assert not any(border for _, _, border in captions)
    with pytest.raises(ValueError, match="unknown pilot"):
        make_pilot("autopilot", 0)
