"""The multi-discrete action space shared by the simulator, the policy and the store.

An action is four branch indices in the order vertical, yaw, longitudinal, lateral;
each index is 0 = up / left / forward / left, 1 = no-op, 2 = down / right / back / right
(ARCHITECTURE.md). The authors' two switches decide how a proposal becomes motion:
``block_backward`` turns a backward longitudinal command into a no-op, and
``first_branch_wins`` lets only the first non-no-op branch (priority vertical > yaw >
longitudinal > lateral) act.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

BRANCHES: Final = ("vertical", "yaw", "longitudinal", "lateral")
N_BRANCHES: Final = 4
N_CHOICES: Final = 3
N_JOINT_ACTIONS: Final = N_CHOICES**N_BRANCHES  # 81
NOOP_INDEX: Final = 1
NOOP: Final[tuple[int, int, int, int]] = (1, 1, 1, 1)
BACKWARD_INDEX: Final = 2  # longitudinal index 2 = back
LONGITUDINAL: Final = 2  # branch position of longitudinal

# Human-readable meaning of each index per branch, for logs, the console and reports.
CHOICE_NAMES: Final = (
    ("up", "hold", "down"),
    ("left", "hold", "right"),
    ("forward", "hold", "back"),
    ("left", "hold", "right"),
)

Action = tuple[int, int, int, int]


class InvalidActionError(ValueError):
    """An action that is not four integers in {0, 1, 2}."""


@dataclass(frozen=True)
class ActionSwitches:
    """How a proposed action is turned into the motion that is executed."""

    block_backward: bool = True
    first_branch_wins: bool = True


def validate_action(action: Sequence[int] | np.ndarray) -> Action:
    """Return ``action`` as a 4-tuple of ints, or raise ``InvalidActionError`` saying why."""
    try:
        arr = np.asarray(action)
        numeric = np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_
    except (TypeError, ValueError) as exc:  # ragged or exotic input
        raise InvalidActionError(f"an action must be 4 integers in {{0, 1, 2}}: {exc}") from exc
    if not numeric:
        raise InvalidActionError(f"action branches must be integers, got {action!r}")
    if arr.shape != (N_BRANCHES,):
        raise InvalidActionError(
            f"an action has {N_BRANCHES} branches {BRANCHES}, got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.integer) and not np.all(np.equal(np.mod(arr, 1), 0)):
        raise InvalidActionError(f"action branches must be integers, got {arr.tolist()}")
    values = tuple(int(v) for v in arr.tolist())
    for name, v in zip(BRANCHES, values, strict=True):
        if v not in (0, 1, 2):
            raise InvalidActionError(f"branch {name!r} must be 0, 1 or 2, got {v}")
    return _four(values)


def _four(values: Sequence[int]) -> Action:
    """``values`` (four branch indices, already checked) as an ``Action``."""
    vertical, yaw, longitudinal, lateral = values
    return (vertical, yaw, longitudinal, lateral)


def effective_action(action: Sequence[int] | np.ndarray, switches: ActionSwitches) -> Action:
    """The action that actually moves the vehicle once the switches are applied."""
    a = list(validate_action(action))
    if switches.block_backward and a[LONGITUDINAL] == BACKWARD_INDEX:
        a[LONGITUDINAL] = NOOP_INDEX
    if switches.first_branch_wins:
        for i, v in enumerate(a):
            if v != NOOP_INDEX:
                return _four([v if j == i else NOOP_INDEX for j in range(N_BRANCHES)])
        return NOOP
    return _four(a)


def action_to_index(action: Sequence[int] | np.ndarray) -> int:
    """Joint index in [0, 81) of a multi-discrete action (vertical is the most significant)."""
    a = validate_action(action)
    idx = 0
    for v in a:
        idx = idx * N_CHOICES + v
    return idx


def index_to_action(index: int) -> Action:
    """Inverse of ``action_to_index``."""
    if not 0 <= int(index) < N_JOINT_ACTIONS:
        raise InvalidActionError(
            f"joint action index must be in [0, {N_JOINT_ACTIONS}), got {index}"
        )
    digits = []
    rest = int(index)
    for _ in range(N_BRANCHES):
        digits.append(rest % N_CHOICES)
        rest //= N_CHOICES
    return _four(digits[::-1])


def all_actions() -> list[Action]:
    """The 81 joint actions in index order."""
    return [index_to_action(i) for i in range(N_JOINT_ACTIONS)]


def describe_action(action: Sequence[int] | np.ndarray) -> str:
    """A short human-readable label, e.g. ``'yaw right'`` or ``'hold'``."""
    a = validate_action(action)
    parts = [f"{BRANCHES[i]} {CHOICE_NAMES[i][v]}" for i, v in enumerate(a) if v != NOOP_INDEX]
    return ", ".join(parts) if parts else "hold"


def distinct_motions(switches: ActionSwitches) -> list[Action]:
    """The distinct motions the vehicle can fly under ``switches``, each as its canonical
    action (the effective action itself), in index order: 8 under the default switches
    (hold, up, down, yaw left/right, forward, lateral left/right), 81 with both off."""
    seen: dict[Action, None] = {}
    for a in all_actions():
        seen.setdefault(effective_action(a, switches), None)
    return sorted(seen, key=action_to_index)
