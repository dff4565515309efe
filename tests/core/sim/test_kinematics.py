"""Body-frame increments and the two action switches, in the kinematics and in the env."""

from __future__ import annotations

import math

import pytest

from core.actions import ActionSwitches, effective_action
from core.sim import InitialCondition
from core.sim.kinematics import Pose, StepSizes, apply_action

SIZES = StepSizes()
START = Pose(10.0, 20.0, 8.0, 0.0)


@pytest.mark.parametrize(
    ("action", "expected"),
    [
        ((0, 1, 1, 1), (10.0, 20.0, 9.0, 0.0)),  # up 1 m
        ((2, 1, 1, 1), (10.0, 20.0, 7.0, 0.0)),  # down
        ((1, 0, 1, 1), (10.0, 20.0, 8.0, math.radians(15))),  # yaw left = counter-clockwise
        ((1, 2, 1, 1), (10.0, 20.0, 8.0, -math.radians(15))),  # yaw right
        ((1, 1, 0, 1), (11.0, 20.0, 8.0, 0.0)),  # forward along the nose
        ((1, 1, 2, 1), (9.0, 20.0, 8.0, 0.0)),  # back
        ((1, 1, 1, 0), (10.0, 20.5, 8.0, 0.0)),  # lateral left 0.5 m
        ((1, 1, 1, 2), (10.0, 19.5, 8.0, 0.0)),  # lateral right
        ((1, 1, 1, 1), (10.0, 20.0, 8.0, 0.0)),  # no-op
    ],
)
def test_increments(action, expected) -> None:
    assert apply_action(START, action, SIZES) == pytest.approx(expected)


def test_motion_is_in_the_body_frame() -> None:
    facing_north = Pose(0.0, 0.0, 5.0, math.pi / 2)
    assert apply_action(facing_north, (1, 1, 0, 1), SIZES)[:2] == pytest.approx((0.0, 1.0))
    assert apply_action(facing_north, (1, 1, 1, 2), SIZES)[:2] == pytest.approx((0.5, 0.0))


def test_first_branch_wins_and_block_backward() -> None:
    both = ActionSwitches()
    assert both.block_backward and both.first_branch_wins  # the authors' defaults
    assert effective_action((0, 2, 0, 2), both) == (0, 1, 1, 1)
    assert effective_action((1, 0, 0, 2), both) == (1, 0, 1, 1)
    assert effective_action((1, 1, 2, 0), both) == (1, 1, 1, 0)  # back blocked, lateral acts
    assert effective_action((1, 1, 2, 1), both) == (1, 1, 1, 1)
    neither = ActionSwitches(block_backward=False, first_branch_wins=False)
    assert effective_action((0, 2, 2, 0), neither) == (0, 2, 2, 0)


def test_env_applies_the_switches(make_env) -> None:
    def first_step(switches: ActionSwitches, action):
        env = make_env(switches=switches)
        river = env.river
        env.reset(options={"ic": InitialCondition.on_river(river, 100.0, z_m=8.0)})
        before = env.pose
        info = env.step(action)[4]
        return before, env.pose, info["effective_action"]

    before, after, eff = first_step(ActionSwitches(), (0, 0, 0, 0))
    assert eff == (0, 1, 1, 1)
    assert after.z == before.z + 1 and after.yaw == before.yaw and after[:2] == before[:2]

    before, after, eff = first_step(ActionSwitches(first_branch_wins=False), (0, 0, 0, 1))
    assert eff == (0, 0, 0, 1)
    assert after.z == before.z + 1
    assert after.yaw == pytest.approx(before.yaw + math.radians(15))
    assert math.dist(after[:2], before[:2]) == pytest.approx(1.0)

    before, after, eff = first_step(ActionSwitches(), (1, 1, 2, 1))
    assert eff == (1, 1, 1, 1) and after == before
    before, after, eff = first_step(ActionSwitches(block_backward=False), (1, 1, 2, 1))
    assert eff == (1, 1, 2, 1) and math.dist(after[:2], before[:2]) == pytest.approx(1.0)
