"""A hand-written river-centring controller that flies from the 16x16 patch grid alone.

It traces the river from the bottom of the view upward, always following the run of
water patches nearest to the previous row's centre (so a tributary forking away is
ignored), then yaws towards the far part of that trace, slides sideways when the near
part is off centre, and otherwise flies forward. Used by ``spar sim --policy scripted``
and as a baseline demonstrator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.actions import Action
from core.perception.patchify import GRID

FORWARD: Action = (1, 1, 0, 1)
YAW_LEFT: Action = (1, 0, 1, 1)
YAW_RIGHT: Action = (1, 2, 1, 1)
SLIDE_LEFT: Action = (1, 1, 1, 0)
SLIDE_RIGHT: Action = (1, 1, 1, 2)


def trace_river(grid: np.ndarray, max_gap_rows: int = 3) -> list[tuple[int, float]]:
    """(row, centre column) of the followed water run, from the bottom row upward.

    Up to ``max_gap_rows`` rows without water (a bridge deck across the view) are
    stepped over; a longer gap is the river's visible end.
    """
    centre = (GRID - 1) / 2
    trace: list[tuple[int, float]] = []
    gap = 0
    for row in range(GRID - 1, -1, -1):
        cols = np.flatnonzero(grid[row])
        if cols.size == 0:
            if trace:
                gap += 1
                if gap > max_gap_rows:
                    break  # the river's visible end (horizon or a bend out of view)
            continue
        gap = 0
        # Split the row into contiguous runs and keep the one nearest the last centre.
        breaks = np.flatnonzero(np.diff(cols) > 1)
        runs = np.split(cols, breaks + 1)
        mids = [0.5 * (r[0] + r[-1]) for r in runs]
        best = int(np.argmin([abs(m - centre) for m in mids]))
        run = runs[best]
        if trace and (run[0] > centre + 1.5 or run[-1] < centre - 1.5):
            break  # the nearest run no longer touches the traced river: a separate blob
        centre = mids[best]
        trace.append((row, centre))
    return trace


@dataclass
class ScriptedPilot:
    """State: the search direction, recent turns (to stop dithering) and blind steps."""

    yaw_threshold: float = 1.2  # patches of far offset before turning
    slide_threshold: float = 2.0  # patches of near offset before sliding sideways
    max_turns_in_a_row: int = 3  # 45 degrees: then fly forward before turning on
    max_blind_forward: int = 8  # steps flown straight when no water is in view
    search_direction: int = 0  # 0 = left, 2 = right (yaw index)
    last_action: Action = FORWARD
    turns_in_a_row: int = 0
    blind_steps: int = 0

    def reset(self) -> None:
        """Forget the search direction and recent turns at the start of an episode."""
        self.search_direction = 0
        self.last_action = FORWARD
        self.turns_in_a_row = 0
        self.blind_steps = 0

    def act(self, obs: np.ndarray) -> Action:
        """The action for a (256,) patch observation (or a (16, 16) grid)."""
        action = self._choose(obs)
        # Turning straight back after a turn is the dithering a 15-degree step invites,
        # and a long spin (a deck or glare hiding the river) ends in a yaw violation:
        # in both cases fly forward and look again.
        if {action, self.last_action} == {YAW_LEFT, YAW_RIGHT}:
            action = FORWARD
        if action in (YAW_LEFT, YAW_RIGHT):
            self.turns_in_a_row += 1
            if self.turns_in_a_row > self.max_turns_in_a_row:
                action = FORWARD
        if action not in (YAW_LEFT, YAW_RIGHT):
            self.turns_in_a_row = 0
        self.last_action = action
        return action

    def _choose(self, obs: np.ndarray) -> Action:
        grid = np.asarray(obs).reshape(GRID, GRID).astype(bool)
        trace = trace_river(grid)
        mid = (GRID - 1) / 2
        if len(trace) < 2:
            # No river in view: usually a deck right below the camera. Fly on for a few
            # steps, then turn on the spot towards where the river was last seen.
            self.blind_steps += 1
            if self.blind_steps <= self.max_blind_forward:
                return FORWARD
            return YAW_LEFT if self.search_direction == 0 else YAW_RIGHT
        self.blind_steps = 0
        far = trace[len(trace) // 2 :]
        near = trace[: max(1, len(trace) // 3)]
        far_offset = float(np.mean([c for _, c in far])) - mid
        near_offset = float(np.mean([c for _, c in near])) - mid
        self.search_direction = 2 if far_offset > 0 else 0
        if abs(far_offset) > self.yaw_threshold:
            return YAW_RIGHT if far_offset > 0 else YAW_LEFT
        if abs(near_offset) > self.slide_threshold:
            return SLIDE_RIGHT if near_offset > 0 else SLIDE_LEFT
        return FORWARD
