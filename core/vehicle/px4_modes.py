"""PX4's custom flight modes as MAVLink carries them in ``HEARTBEAT.custom_mode``.

PX4 packs a main mode in bits 16-23 and an auto sub-mode in bits 24-31; MAVSDK decodes
the same layout, so the vehicle simulator speaks it to be read as a PX4 autopilot.
"""

from __future__ import annotations

from enum import StrEnum


class FlightMode(StrEnum):
    """The modes the console deals with (names follow MAVSDK's ``FlightMode``)."""

    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    RETURN_TO_LAUNCH = "RETURN_TO_LAUNCH"
    LAND = "LAND"
    OFFBOARD = "OFFBOARD"
    POSCTL = "POSCTL"
    UNKNOWN = "UNKNOWN"


_MAIN_AUTO = 4
_MAIN_POSCTL = 3
_MAIN_OFFBOARD = 6
_AUTO_SUB = {
    FlightMode.READY: 1,
    FlightMode.TAKEOFF: 2,
    FlightMode.HOLD: 3,  # AUTO.LOITER
    FlightMode.RETURN_TO_LAUNCH: 5,
    FlightMode.LAND: 6,
}


def encode_custom_mode(mode: FlightMode) -> int:
    """``custom_mode`` of a PX4 heartbeat in ``mode``."""
    if mode is FlightMode.OFFBOARD:
        return _MAIN_OFFBOARD << 16
    if mode is FlightMode.POSCTL:
        return _MAIN_POSCTL << 16
    if mode in _AUTO_SUB:
        return (_MAIN_AUTO << 16) | (_AUTO_SUB[mode] << 24)
    raise ValueError(f"no PX4 custom mode for {mode}")


def decode_mode(main_mode: int, sub_mode: int) -> FlightMode:
    """The mode ``MAV_CMD_DO_SET_MODE`` asks for (param2 main, param3 sub)."""
    if main_mode == _MAIN_OFFBOARD:
        return FlightMode.OFFBOARD
    if main_mode == _MAIN_POSCTL:
        return FlightMode.POSCTL
    if main_mode == _MAIN_AUTO:
        for mode, sub in _AUTO_SUB.items():
            if sub == sub_mode:
                return mode
    return FlightMode.UNKNOWN
