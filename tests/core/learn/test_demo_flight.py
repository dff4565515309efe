"""A watched HITL episode: the observer sees every step and changes nothing."""

from __future__ import annotations

import pytest

from core.learn.demo_flight import (
    AGENT_CAPTION_RGB,
    OVERRIDE_CAPTION_RGB,
    fly_demo,
    step_caption,
)
from core.model.novice import load_novice
from core.overseer import OverseerDecision, ScriptedOverseer
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv


@pytest.fixture(scope="module")
def env() -> RiverEnv:
    return RiverEnv(RiverConfig(preset="medium", river_seed=0, max_steps=70))


def test_watching_does_not_change_the_episode(env: RiverEnv) -> None:
    net, _ = load_novice()
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=0), env), ic_seed=0)
    episode = fly_episode(rig, net, seed=0)
    plain = episode.history
    flight = fly_demo(env, net, ScriptedOverseer(seed=0), ic_seed=0, seed=0, record_frames=False)
    assert flight.episode == episode
    assert [s.executed_action for s in flight.steps] == [s.executed_action for s in plain]
    assert len(flight.trajectory) == len(plain) + 1  # the reset pose, then one per step
    assert flight.overrides == [s.intervened for s in plain] and any(flight.overrides)


def test_frames_and_captions_say_who_flew(env: RiverEnv) -> None:
    net, _ = load_novice()
    flight = fly_demo(env, net, ScriptedOverseer(seed=0), ic_seed=0, seed=0)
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
