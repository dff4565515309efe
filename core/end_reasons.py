"""Why an episode (a simulated run or a real sortie) ended; names exactly as the authors'."""

from __future__ import annotations

from enum import StrEnum


class EndReason(StrEnum):
    COLLISION = "Collision"
    OUT_OF_VOLUME_HORIZONTAL = "OutOfVolumeHorizontal"
    OUT_OF_VOLUME_VERTICAL = "OutOfVolumeVertical"
    YAW_OVER_DEVIATION = "YawOverDeviation"
    IDLE = "Idle"
    MAX_STEP_REACHED = "MaxStepReached"
    SUCCESS = "Success"

    @property
    def is_safety_violation(self) -> bool:
        """Endings that a conservative overseer is supposed to prevent."""
        return self in SAFETY_VIOLATIONS

    @property
    def is_truncation(self) -> bool:
        """Gymnasium distinguishes a time limit (truncated) from a terminal state."""
        return self is EndReason.MAX_STEP_REACHED


SAFETY_VIOLATIONS = frozenset(
    {
        EndReason.COLLISION,
        EndReason.OUT_OF_VOLUME_HORIZONTAL,
        EndReason.OUT_OF_VOLUME_VERTICAL,
        EndReason.YAW_OVER_DEVIATION,
    }
)
