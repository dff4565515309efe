"""What the MAVLink vehicle simulator sends: PX4's heartbeat, telemetry and replies.

Each function writes one group of messages on a pymavlink ``MAVLink`` encoder
(``connection.mav``) from the state it is handed, so the simulator's command handling
and physics (``core.vehicle.simulator``) stay apart from the wire format. Poses are the
river's local ENU frame; the messages carry PX4's local NED and geodetic coordinates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from core.sim.kinematics import Pose
from core.vehicle.geo import GeoOrigin, enu_yaw_to_ned_deg
from core.vehicle.px4_modes import FlightMode, encode_custom_mode

IN_AIR_ALTITUDE_M = 0.2  # above this the vehicle reports itself in the air


def send_heartbeat(m: mav.MAVLink, *, armed: bool, mode: FlightMode) -> None:
    """PX4's heartbeat: a quadrotor, armed or not, in ``mode``."""
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    state = mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY
    m.heartbeat_send(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, encode_custom_mode(mode), state
    )


def send_position(
    m: mav.MAVLink, pose: Pose, origin: GeoOrigin, *, gps_ok: bool, time_boot_ms: Callable[[], int]
) -> None:
    """Attitude, local position and (with a GPS fix) the global position of ``pose``;
    each message is stamped with ``time_boot_ms()`` as it is sent."""
    p, o = pose, origin
    yaw_ned = math.radians(enu_yaw_to_ned_deg(p.yaw))
    m.attitude_send(time_boot_ms(), 0.0, 0.0, yaw_ned, 0.0, 0.0, 0.0)
    m.local_position_ned_send(time_boot_ms(), p.y, p.x, -p.z, 0.0, 0.0, 0.0)
    if gps_ok:
        lat, lon = o.to_geodetic(p.x, p.y)
        hdg = int((math.degrees(yaw_ned) % 360.0) * 100)
        m.global_position_int_send(
            time_boot_ms(),
            int(lat * 1e7),
            int(lon * 1e7),
            int((o.alt_m + p.z) * 1e3),
            int(p.z * 1e3),
            0,
            0,
            0,
            hdg,
        )


def send_status(
    m: mav.MAVLink,
    pose: Pose,
    home: Pose,
    origin: GeoOrigin,
    *,
    battery_pct: float,
    gps_ok: bool,
    satellites: int,
) -> None:
    """System status, battery, GPS, landed state and the home position."""
    p, o = pose, origin
    sensors = (
        mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | mav.MAV_SYS_STATUS_SENSOR_GPS
    )
    healthy = sensors if gps_ok else sensors & ~mav.MAV_SYS_STATUS_SENSOR_GPS
    if gps_ok:  # PX4 reports its pre-arm checks as passed through this bit
        sensors |= mav.MAV_SYS_STATUS_PREARM_CHECK
        healthy |= mav.MAV_SYS_STATUS_PREARM_CHECK
    voltage_mv = int((13.2 + 3.6 * battery_pct / 100.0) * 1000)
    m.sys_status_send(
        sensors,
        sensors,
        healthy,
        100,
        voltage_mv,
        1000,
        int(battery_pct),
        0,
        0,
        0,
        0,
        0,
        0,
    )
    cells = [voltage_mv // 4] * 4 + [65535] * 6
    m.battery_status_send(
        0,
        mav.MAV_BATTERY_FUNCTION_ALL,
        mav.MAV_BATTERY_TYPE_LIPO,
        2500,
        cells,
        1000,
        -1,
        -1,
        int(battery_pct),
    )
    lat, lon = o.to_geodetic(p.x, p.y)
    fix = mav.GPS_FIX_TYPE_3D_FIX if gps_ok else mav.GPS_FIX_TYPE_NO_FIX
    sats = satellites if gps_ok else 3
    m.gps_raw_int_send(
        int(time.monotonic() * 1e6),
        fix,
        int(lat * 1e7),
        int(lon * 1e7),
        int((o.alt_m + p.z) * 1e3),
        80,
        120,
        0,
        65535,
        sats,
    )
    landed = (
        mav.MAV_LANDED_STATE_IN_AIR if p.z > IN_AIR_ALTITUDE_M else mav.MAV_LANDED_STATE_ON_GROUND
    )
    m.extended_sys_state_send(mav.MAV_VTOL_STATE_UNDEFINED, landed)
    send_home_position(m, home, origin)


def send_home_position(m: mav.MAVLink, home: Pose, origin: GeoOrigin) -> None:
    """Where the vehicle took off from (geodetic and local NED)."""
    o, h = origin, home
    lat, lon = o.to_geodetic(h.x, h.y)
    m.home_position_send(
        int(lat * 1e7),
        int(lon * 1e7),
        int(o.alt_m * 1e3),
        h.y,
        h.x,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
    )


def send_autopilot_version(m: mav.MAVLink) -> None:
    """The capabilities MAVSDK checks before it offers offboard control."""
    caps = (
        mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    )
    m.autopilot_version_send(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18)


def send_param_value(m: mav.MAVLink, params: dict[str, float], name: str) -> None:
    """The value of parameter ``name`` (nothing for a parameter it does not have)."""
    if name in params:
        names = sorted(params)
        m.param_value_send(
            name.encode(), params[name], mav.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
        )
