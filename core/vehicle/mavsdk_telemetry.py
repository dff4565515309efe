"""MAVSDK's side of a vehicle link: its telemetry streams into a ``TelemetryCache``, its logs.

``subscribe_telemetry`` wires every stream the vehicle reads (local position, global
position, attitude, battery, GPS, flight mode, armed and in-air state, the autopilot's
own heartbeat) into the cache, in the loop's local ENU convention; ``route_mavsdk_logs``
sends MAVSDK's own log lines to Python logging. The MAVSDK objects are untyped (the
native binding ships no stubs), hence the ``Any`` of the callbacks.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

from core.runner.types import VehiclePose
from core.vehicle.geo import ned_deg_to_enu_yaw, ned_to_pose
from core.vehicle.telemetry import TelemetryCache

AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1: heartbeats of other components don't count


def subscribe_telemetry(cache: TelemetryCache, tel: Any, direct: Any, system_id: int) -> None:
    """Feed ``cache`` from MAVSDK's ``Telemetry`` plugin ``tel`` and ``MavlinkDirect`` plugin
    ``direct`` of the autopilot ``system_id``."""

    def on_pos_ned(pv: Any, _: Any) -> None:
        p = pv.position
        yaw = cache.get().yaw_deg
        cache.update(
            pose=ned_to_pose(p.north_m, p.east_m, p.down_m, yaw if math.isfinite(yaw) else 0.0),
            position_report=True,
        )

    def on_position(p: Any, _: Any) -> None:
        cache.update(
            lat_deg=p.latitude_deg,
            lon_deg=p.longitude_deg,
            abs_alt_m=p.absolute_altitude_m,
            rel_alt_m=p.relative_altitude_m,
        )

    def on_attitude(a: Any, _: Any) -> None:
        snap = cache.get()
        changes: dict[str, Any] = {
            "roll_deg": a.roll_deg,
            "pitch_deg": a.pitch_deg,
            "yaw_deg": a.yaw_deg,
        }
        if snap.pose is not None:
            p = snap.pose
            changes["pose"] = VehiclePose(p.x_m, p.y_m, p.z_m, ned_deg_to_enu_yaw(a.yaw_deg))
        cache.update(**changes)

    def on_heartbeat(msg: Any, _: Any) -> None:
        if msg.system_id == system_id and msg.component_id == AUTOPILOT_COMPONENT_ID:
            cache.update(heartbeat_at=time.monotonic())

    cache.update(heartbeat_at=time.monotonic())  # first_autopilot just heard one
    tel.subscribe_position_velocity_ned(on_pos_ned)
    tel.subscribe_position(on_position)
    tel.subscribe_attitude_euler(on_attitude)
    tel.subscribe_battery(
        lambda b, _: cache.update(battery_pct=b.remaining_percent, battery_v=b.voltage_v)
    )
    tel.subscribe_gps_info(
        lambda g, _: cache.update(
            gps_fix=int(g.fix_type), satellites=int(g.num_satellites), gps_reported=True
        )
    )
    tel.subscribe_flight_mode(lambda m, _: cache.update(flight_mode=_mode_name(m)))
    tel.subscribe_armed(lambda a, _: cache.update(armed=bool(a)))
    tel.subscribe_in_air(lambda a, _: cache.update(in_air=bool(a)))
    direct.subscribe_message("HEARTBEAT", on_heartbeat)


_LOGS_ROUTED = threading.Event()


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (``mavsdk``), warnings and up only."""
    if _LOGS_ROUTED.is_set():
        return
    from mavsdk import LogLevel, log_subscribe

    log = logging.getLogger("mavsdk")

    def forward(level: Any, message: str, file: str | None, line: int) -> bool:
        if level >= LogLevel.WARN:
            log.warning("%s (%s:%s)", message, file, line)
        return True  # handled: keep MAVSDK's debug chatter off stderr

    log_subscribe(forward)
    _LOGS_ROUTED.set()


def _mode_name(mode: Any) -> str:
    name = getattr(mode, "name", str(mode))
    return str(name)
