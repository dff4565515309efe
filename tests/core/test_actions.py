"""The shared action space: validation, the two switches and the joint index."""

from __future__ import annotations

import numpy as np
import pytest

from core.actions import (
    N_JOINT_ACTIONS,
    NOOP,
    ActionSwitches,
    InvalidActionError,
    action_to_index,
    all_actions,
    describe_action,
    effective_action,
    index_to_action,
    validate_action,
)
from tests.exact import raises_exactly

BOTH_ON = ActionSwitches()
BOTH_OFF = ActionSwitches(block_backward=False, first_branch_wins=False)


@pytest.mark.parametrize(
    "bad",
    [
        (1, 1, 1),
        (1, 1, 1, 1, 1),
        (1, 1, 1, 3),
        (-1, 1, 1, 1),
        (1, 1, 1, 1.5),
        ("a", "b", "c", "d"),
        (None, 1, 1, 1),
        [[1], [1, 2]],
    ],
)
def test_bad_actions_are_refused_with_a_reason(bad) -> None:
    with pytest.raises(InvalidActionError) as info:
        validate_action(bad)
    assert str(info.value)


def test_integral_floats_and_numpy_ints_are_accepted() -> None:
    assert validate_action(np.array([1.0, 2.0, 0.0, 1.0])) == (1, 2, 0, 1)
    assert validate_action(np.array([0, 1, 2, 1], dtype=np.int8)) == (0, 1, 2, 1)


def test_block_backward_turns_back_into_noop() -> None:
    only_block = ActionSwitches(block_backward=True, first_branch_wins=False)
    assert effective_action((1, 1, 2, 1), only_block) == NOOP
    assert effective_action((0, 1, 2, 2), only_block) == (0, 1, 1, 2)
    assert effective_action((1, 1, 2, 1), BOTH_OFF) == (1, 1, 2, 1)


def test_first_branch_wins_keeps_the_highest_priority_branch() -> None:
    only_first = ActionSwitches(block_backward=False, first_branch_wins=True)
    # vertical > yaw > longitudinal > lateral
    assert effective_action((0, 2, 0, 0), only_first) == (0, 1, 1, 1)
    assert effective_action((1, 2, 0, 0), only_first) == (1, 2, 1, 1)
    assert effective_action((1, 1, 0, 2), only_first) == (1, 1, 0, 1)
    assert effective_action((1, 1, 1, 2), only_first) == (1, 1, 1, 2)
    assert effective_action((0, 2, 0, 0), BOTH_OFF) == (0, 2, 0, 0)


def test_with_both_switches_a_blocked_back_lets_the_next_branch_act() -> None:
    # Backward is blocked first, so the lateral command is the first non-no-op left.
    assert effective_action((1, 1, 2, 0), BOTH_ON) == (1, 1, 1, 0)


def test_both_switches_leave_eight_distinct_motions_and_the_noop() -> None:
    motions = {effective_action(a, BOTH_ON) for a in all_actions()}
    assert len(motions) == 8  # 4 branches x 2 directions, minus back, plus the no-op
    assert NOOP in motions


def test_joint_index_round_trips_over_all_81_actions() -> None:
    actions = all_actions()
    assert len(actions) == N_JOINT_ACTIONS == 81
    assert len(set(actions)) == 81
    for i, a in enumerate(actions):
        assert action_to_index(a) == i
        assert index_to_action(i) == a
    assert action_to_index(NOOP) == 40
    with pytest.raises(InvalidActionError):
        index_to_action(81)


def test_describe_names_the_moving_branches() -> None:
    assert describe_action(NOOP) == "hold"
    assert describe_action((0, 1, 1, 2)) == "vertical up, lateral right"


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (("a", "b", "c", "d"), "action branches must be integers, got ('a', 'b', 'c', 'd')"),
        (
            (1, 1, 1),
            "an action has 4 branches ('vertical', 'yaw', 'longitudinal', 'lateral'),"
            " got shape (3,)",
        ),
        ((1.5, 1, 1, 1), "action branches must be integers, got [1.5, 1.0, 1.0, 1.0]"),
        ((1, 1, 1, 3), "branch 'lateral' must be 0, 1 or 2, got 3"),
        ((-1, 1, 1, 1), "branch 'vertical' must be 0, 1 or 2, got -1"),
    ],
)
def test_a_refused_action_says_exactly_what_is_wrong(action, message) -> None:
    with raises_exactly(InvalidActionError, message):
        validate_action(action)


def test_ragged_input_and_bad_indices_say_what_an_action_is() -> None:
    with pytest.raises(InvalidActionError, match=r"^an action must be 4 integers in \{0, 1, 2\}: "):
        validate_action([[1, 1], [1]])  # type: ignore[list-item]
    with raises_exactly(InvalidActionError, "joint action index must be in [0, 81), got 81"):
        index_to_action(81)
    with raises_exactly(InvalidActionError, "joint action index must be in [0, 81), got -1"):
        index_to_action(-1)
