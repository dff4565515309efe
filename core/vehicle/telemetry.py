"""The latest telemetry of a MAVLink vehicle, as the console shows it and each step stores it."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from core.runner.types import VehiclePose

FIX_3D = 3  # MAVLink GPS_FIX_TYPE_3D_FIX; higher values (DGPS, RTK) are better fixes
FIX_NAMES = ("no_gps", "no_fix", "2d", "3d", "dgps", "rtk_float", "rtk_fixed")


@dataclass(frozen=True)
class Telemetry:
    """One snapshot: local ENU pose, geodetic position, attitude, battery, GPS, mode, link."""

    pose: VehiclePose | None = None  # local ENU (x east, y north, z up, yaw CCW from east)
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    abs_alt_m: float = math.nan
    rel_alt_m: float = math.nan
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    yaw_deg: float = math.nan  # heading, clockwise from north
    battery_pct: float = math.nan
    battery_v: float = math.nan
    gps_fix: int = 0  # MAVLink GPS_FIX_TYPE
    satellites: int = 0
    gps_reported: bool = False  # a GPS report has arrived (0 satellites is then a fact)
    flight_mode: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    heartbeat_at: float = -math.inf  # time.monotonic() of the autopilot's last heartbeat

    def heartbeat_age_s(self, now: float | None = None) -> float:
        """Seconds since the last heartbeat (inf before the first)."""
        return (time.monotonic() if now is None else now) - self.heartbeat_at

    @property
    def gps_fix_name(self) -> str:
        """The fix type as a word ("3d", "no_fix", ...)."""
        return FIX_NAMES[self.gps_fix] if 0 <= self.gps_fix < len(FIX_NAMES) else "unknown"

    def as_dict(self, now: float | None = None) -> dict[str, Any]:
        """JSON-ready (NaN -> None), with the link's heartbeat age; for steps and the console."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if key in ("pose", "heartbeat_at"):
                continue
            out[key] = None if isinstance(value, float) and not math.isfinite(value) else value
        p = self.pose
        out["pose"] = (
            {"x": p.x_m, "y": p.y_m, "z": p.z_m, "yaw": p.yaw_rad} if p is not None else None
        )
        out["gps_fix"] = self.gps_fix_name
        age = self.heartbeat_age_s(now)
        out["heartbeat_age_s"] = round(age, 3) if math.isfinite(age) else None
        return out


@dataclass
class TelemetryCache:
    """Thread-safe latest values, written by MAVSDK's callback thread, read by the loop.

    ``wait_for`` lets the loop block until a condition on a new snapshot holds (a setpoint
    reached) without polling the C library.
    """

    _snapshot: Telemetry = field(default_factory=Telemetry)
    _cond: threading.Condition = field(default_factory=threading.Condition)
    position_updates: int = 0  # local-position reports received (for telemetry_hz)

    def update(self, *, position_report: bool = False, **changes: Any) -> None:
        """Replace some fields and wake any waiter (``position_report``: a new local position)."""
        with self._cond:
            self._snapshot = replace(self._snapshot, **changes)
            self.position_updates += int(position_report)
            self._cond.notify_all()

    def get(self) -> Telemetry:
        """The latest snapshot."""
        with self._cond:
            return self._snapshot

    def wait_for(
        self, predicate: Callable[[Telemetry], bool], timeout_s: float
    ) -> Telemetry | None:
        """The first snapshot satisfying ``predicate`` within ``timeout_s`` (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self._snapshot):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._snapshot
