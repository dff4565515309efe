"""Failsafe events: what tripped, why, and what was done about it (stored by the server)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class FailsafeKind(StrEnum):
    """What tripped; the value is the store's ``failsafe_events.kind``."""

    LINK_LOSS = "link_loss"
    GEOFENCE = "geofence"
    LOW_BATTERY = "low_battery"
    NO_GPS = "no_gps"
    COMMAND_REJECTED = "command_rejected"
    COMMAND_TIMEOUT = "command_timeout"


class FailsafeResponse(StrEnum):
    """What the failsafe did."""

    HOLD = "hold"  # the vehicle was told to hold; the sortie pauses
    REFUSE = "refuse"  # the command was not sent; the step stays open
    RETURN_TO_LAUNCH = "rtl"


@dataclass(frozen=True)
class FailsafeEvent:
    """One failsafe trip, ready for ``storage.audit.record_failsafe(**event.record())``."""

    kind: FailsafeKind
    reason: str  # what the overseer reads
    response: FailsafeResponse
    t: int | None = None  # the step it concerns, when one does
    pause: bool = False  # the sortie must pause until someone resumes it
    detail: dict[str, Any] = field(default_factory=dict)
    at: float = field(default_factory=time.time)  # unix seconds

    def record(self) -> dict[str, Any]:
        """Keyword arguments of ``storage.audit.record_failsafe`` (the caller adds the sortie)."""
        detail: dict[str, Any] = {
            "reason": self.reason,
            "response": self.response.value,
            "pause": self.pause,
        }
        detail.update(self.detail)
        detail["at"] = self.at
        return {"kind": self.kind.value, "t": self.t, "detail": detail}
