"""A MAVLink vehicle simulator: a PX4-speaking autopilot flying the simulator's river.

It answers what MAVSDK asks of a PX4 autopilot on a loopback link (pymavlink): heartbeats,
position / attitude / battery / GPS / landed-state telemetry, arming, takeoff, offboard
position setpoints, mode changes (HOLD, LAND, RTL answered here: MAVSDK's ActionServer
would deny them) and parameters. Its pose lives in the river's local ENU frame (x east,
y north, z up; the local NED origin is the river's origin), so ``frame()`` renders the
first-person view the drone would see at its pose. Faults are injected on command: drop
the link, drain the battery, lose GPS, refuse a command. Every command and every new
setpoint it receives is logged with its arrival time (``log``), for tests and the link
benchmark. The messages it sends are written by ``core.vehicle.sim_telemetry``, its
motion by ``core.vehicle.sim_motion``; this module holds its state, the commands it
answers and the mode changes PX4 would make.

Run on its own (``core.vehicle.sim_cli``): ``python -m core.vehicle --url
udpout:127.0.0.1:14540`` (the vehicle then connects with ``udpin://127.0.0.1:14540``);
faults are typed on stdin.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from core.runner.types import Frame, VehiclePose
from core.sim import RiverEnv
from core.sim.camera import make_camera
from core.sim.kinematics import Pose
from core.sim.renderer import render_water_mask
from core.vehicle.config import SimSettings
from core.vehicle.geo import ned_deg_to_enu_yaw
from core.vehicle.px4_modes import FlightMode, decode_mode
from core.vehicle.sim_motion import fly_toward
from core.vehicle.sim_telemetry import (
    IN_AIR_ALTITUDE_M,
    send_autopilot_version,
    send_heartbeat,
    send_home_position,
    send_param_value,
    send_position,
    send_status,
)

# Commands that can be refused by fault injection, by the name used in ``refuse``.
COMMAND_NAMES = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: "arm",
    mav.MAV_CMD_NAV_TAKEOFF: "takeoff",
    mav.MAV_CMD_NAV_LAND: "land",
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: "rtl",
    mav.MAV_CMD_DO_SET_MODE: "set_mode",
}
OFFBOARD_SETPOINT_TIMEOUT_S = 0.5  # PX4 leaves offboard when setpoints stop this long


@dataclass(frozen=True)
class SimEvent:
    """Something the vehicle received: a command, a mode change, a new setpoint."""

    kind: str  # "command", "setpoint", "mode"
    received_at: float  # time.monotonic()
    detail: dict[str, Any]


class MavlinkVehicleSim:
    """The simulated autopilot; ``start()`` runs it on a thread, ``stop()`` ends it.

    ``url`` is a pymavlink endpoint: ``udpout:127.0.0.1:PORT`` (the vehicle listens with
    ``udpin://``) or ``tcpin:127.0.0.1:PORT`` (the vehicle connects with ``tcpout://``).
    """

    def __init__(self, url: str, settings: SimSettings | None = None) -> None:
        self.url = url
        self.settings = s = settings or SimSettings()
        self.env = RiverEnv(preset=s.preset, river_seed=s.river_seed, display_size=s.display_size)
        self.env.reset(seed=s.ic_seed)
        spawn = self.env.pose
        self.home = Pose(spawn.x, spawn.y, 0.0, spawn.yaw)
        self._pose = self.home
        cfg = self.env.config
        self._mask_camera = make_camera(
            cfg.mask_size,
            cfg.mask_size,
            cfg.fov_deg,
            cfg.pitch_deg,
            aspect=s.display_size[0] / s.display_size[1],
        )
        self._lock = threading.Lock()
        self.log: list[SimEvent] = []
        self.on_event: Callable[[SimEvent], None] | None = None  # each logged event, as it comes
        self.armed = False
        self.mode = FlightMode.HOLD
        self.battery_pct = 100.0
        self.gps_ok = True
        self.refused: set[str] = set()
        self._link_down_until = 0.0
        self._target: Pose | None = None  # the setpoint being flown to
        self._offboard_target: Pose | None = None
        self._last_setpoint_at = -math.inf
        self._params: dict[str, float] = {"MIS_TAKEOFF_ALT": s.takeoff_altitude_m}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._conn: Any = None
        self._boot = time.monotonic()
        self._started = threading.Event()
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> MavlinkVehicleSim:
        """Open the link and run on a background thread."""
        self._conn = mavutil.mavlink_connection(
            self.url, source_system=1, source_component=1, dialect="common"
        )
        self._thread = threading.Thread(target=self._run, name="mavlink-vehicle-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> MavlinkVehicleSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------- faults
    def drop_link(self, seconds: float) -> None:
        """Go silent (send nothing, hear nothing) for ``seconds``."""
        self._link_down_until = time.monotonic() + float(seconds)

    def restore_link(self) -> None:
        """End a dropped link at once."""
        self._link_down_until = 0.0

    def drain_battery(self, to_pct: float) -> None:
        """Set the remaining battery charge (percent)."""
        self.battery_pct = float(np.clip(to_pct, 0.0, 100.0))

    def lose_gps(self, lost: bool = True) -> None:
        """Lose (or regain) the GPS fix."""
        self.gps_ok = not lost

    def refuse(self, command: str, refused: bool = True) -> None:
        """Deny (or accept again) a command: arm, takeoff, land, rtl, set_mode, offboard, hold."""
        (self.refused.add if refused else self.refused.discard)(command)

    # ------------------------------------------------------------------ reading
    @property
    def pose(self) -> VehiclePose:
        """Current pose in the river's local ENU frame."""
        p = self._pose
        return VehiclePose(p.x, p.y, p.z, p.yaw)

    @property
    def link_up(self) -> bool:
        """The link is not dropped by fault injection."""
        return time.monotonic() >= self._link_down_until

    def events(self, kind: str | None = None) -> list[SimEvent]:
        """A copy of the received-event log (of one kind)."""
        with self._lock:
            return [e for e in self.log if kind is None or e.kind == kind]

    def frame(self, t: int = 0) -> Frame:
        """The first-person view at the current pose, with its ground-truth mask."""
        p = self._pose
        pose = Pose(p.x, p.y, max(p.z, 0.5), p.yaw)
        mask, _ = render_water_mask(self._mask_camera, self.env.river, pose)
        env, size = self.env, self.settings.display_size
        return Frame(
            t=t,
            truth_mask=mask.astype(np.float32),
            render=lambda: env.render_rgb(size, pose=pose),
            pose=VehiclePose(p.x, p.y, p.z, p.yaw),
        )

    # --------------------------------------------------------------------- loop
    def _run(self) -> None:
        s = self.settings
        periods = {
            "heartbeat": 1.0 / s.heartbeat_hz,
            "fast": 1.0 / s.telemetry_hz,
            "status": 1.0 / s.status_hz,
        }
        due = dict.fromkeys(periods, 0.0)
        dt = 1.0 / s.tick_hz
        last = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                self._receive(now)
                self._integrate(now - last)
                last = now
                if self.link_up:
                    for name, period in periods.items():
                        if now >= due[name]:
                            due[name] = now + period
                            self._send(name)
                self._wait(dt)
        except Exception as exc:  # a dying simulator must say why, not hang its tests
            self.error = exc
            raise

    def _wait(self, timeout: float) -> None:
        sock = getattr(self._conn, "port", None)
        if sock is not None and hasattr(sock, "fileno"):
            try:
                select.select([sock], [], [], timeout)
                return
            except (OSError, ValueError):
                pass
        time.sleep(timeout)

    def _receive(self, now: float) -> None:
        while True:
            msg = self._conn.recv_match(blocking=False)
            if msg is None:
                return
            if not self.link_up:
                continue  # a dead link hears nothing
            kind = msg.get_type()
            if kind == "COMMAND_LONG":
                self._command(msg, now)
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                self._setpoint(msg, now)
            elif kind == "PARAM_SET":
                name = msg.param_id.rstrip("\x00")
                self._params[name] = float(msg.param_value)
                send_param_value(self._conn.mav, self._params, name)
            elif kind == "PARAM_REQUEST_READ":
                send_param_value(self._conn.mav, self._params, msg.param_id.rstrip("\x00"))

    def _record(self, kind: str, now: float, **detail: Any) -> None:
        event = SimEvent(kind, now, detail)
        with self._lock:
            self.log.append(event)
        if self.on_event is not None:
            self.on_event(event)

    # ----------------------------------------------------------------- commands
    def _command(self, msg: Any, now: float) -> None:
        cmd = int(msg.command)
        name = COMMAND_NAMES.get(cmd)
        result = self._execute_command(cmd, msg, now) if name not in self.refused else None
        if result is None:
            result = mav.MAV_RESULT_DENIED
        if name is not None:
            self._record(
                "command",
                now,
                name=name,
                params=[msg.param1, msg.param2, msg.param3, msg.param7],
                result=int(result),
            )
        # Addressed to the sender: MAVSDK drops acks meant for another system.
        self._conn.mav.command_ack_send(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _execute_command(self, cmd: int, msg: Any, now: float) -> int | None:
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(bool(round(msg.param1)))
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff()
        if cmd == mav.MAV_CMD_NAV_LAND:
            return self._set_mode(FlightMode.LAND, now)
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._set_mode(FlightMode.RETURN_TO_LAUNCH, now)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            return self._set_mode(decode_mode(int(msg.param2), int(msg.param3)), now)
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(msg.param1))
        if cmd in (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                send_autopilot_version(self._conn.mav)
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _arm(self, arm: bool) -> int:
        if arm and not self.gps_ok:
            return mav.MAV_RESULT_DENIED  # PX4's pre-arm check: no global position
        if not arm and self._pose.z > IN_AIR_ALTITUDE_M:
            return mav.MAV_RESULT_DENIED  # never disarm in the air
        self.armed = arm
        if not arm:
            self.mode = FlightMode.HOLD
        return mav.MAV_RESULT_ACCEPTED

    def _takeoff(self) -> int:
        if not self.armed or "takeoff" in self.refused:
            return mav.MAV_RESULT_DENIED
        p = self._pose
        self._target = Pose(p.x, p.y, self._params["MIS_TAKEOFF_ALT"], p.yaw)
        self.mode = FlightMode.TAKEOFF
        return mav.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: FlightMode, now: float) -> int | None:
        named = {
            FlightMode.OFFBOARD: "offboard",
            FlightMode.HOLD: "hold",
            FlightMode.LAND: "land",
            FlightMode.RETURN_TO_LAUNCH: "rtl",
        }.get(mode)
        if named in self.refused or mode is FlightMode.UNKNOWN:
            return None
        p = self._pose
        if mode is FlightMode.OFFBOARD:
            # PX4 enters offboard only while setpoints are streaming.
            if now - self._last_setpoint_at > OFFBOARD_SETPOINT_TIMEOUT_S or not self.armed:
                return None
            self._target = self._offboard_target
        elif mode is FlightMode.HOLD:
            self._target = Pose(p.x, p.y, p.z, p.yaw)
        elif mode is FlightMode.LAND:
            self._target = Pose(p.x, p.y, 0.0, p.yaw)
        elif mode is FlightMode.RETURN_TO_LAUNCH:
            self._target = Pose(self.home.x, self.home.y, max(p.z, 5.0), p.yaw)
        self.mode = mode
        self._record("mode", now, mode=mode.value)
        return mav.MAV_RESULT_ACCEPTED

    def _setpoint(self, msg: Any, now: float) -> None:
        target = Pose(
            float(msg.y), float(msg.x), -float(msg.z), ned_deg_to_enu_yaw(math.degrees(msg.yaw))
        )
        self._last_setpoint_at = now
        if target != self._offboard_target:
            self._record("setpoint", now, x=target.x, y=target.y, z=target.z, yaw=target.yaw)
            self._offboard_target = target
            if self.mode is FlightMode.OFFBOARD:
                self._target = target

    def _request_message(self, message_id: int) -> int:
        if message_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            send_autopilot_version(self._conn.mav)
        elif message_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            send_home_position(self._conn.mav, self.home, self.settings.origin)
        else:
            return mav.MAV_RESULT_UNSUPPORTED
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ physics
    def _integrate(self, dt: float) -> None:
        s = self.settings
        now = time.monotonic()
        if (
            self.mode is FlightMode.OFFBOARD
            and now - self._last_setpoint_at > OFFBOARD_SETPOINT_TIMEOUT_S
        ):
            self._set_mode(FlightMode.HOLD, now)  # PX4's offboard-loss failsafe
        if self.armed and self._pose.z > IN_AIR_ALTITUDE_M:
            self.battery_pct = max(0.0, self.battery_pct - s.battery_drain_pct_per_min * dt / 60.0)
        target = self._target
        if target is None or not self.armed:
            return
        x, y, z, yaw = fly_toward(
            self._pose,
            target,
            dt,
            max_speed_m_s=s.max_speed_m_s,
            max_climb_m_s=s.max_climb_m_s,
            max_yaw_rate_deg_s=s.max_yaw_rate_deg_s,
        )
        self._pose = Pose(x, y, max(z, 0.0), yaw)
        arrived = abs(x - target.x) + abs(y - target.y) + abs(z - target.z) < 1e-6
        if self.mode is FlightMode.TAKEOFF and arrived:
            self.mode = FlightMode.HOLD
        elif self.mode is FlightMode.RETURN_TO_LAUNCH and arrived and z > 0.0:
            self._target = Pose(x, y, 0.0, yaw)
        if self.mode in (FlightMode.LAND, FlightMode.RETURN_TO_LAUNCH) and self._pose.z <= 0.0:
            self.armed = False  # PX4 auto-disarms after touchdown
            self.mode = FlightMode.HOLD
            self._target = None

    # ---------------------------------------------------------------- telemetry
    def _send(self, group: str) -> None:
        m, p, s = self._conn.mav, self._pose, self.settings
        if group == "heartbeat":
            send_heartbeat(m, armed=self.armed, mode=self.mode)
        elif group == "fast":
            send_position(m, p, s.origin, gps_ok=self.gps_ok, time_boot_ms=self._time_boot_ms)
        else:
            send_status(
                m,
                p,
                self.home,
                s.origin,
                battery_pct=self.battery_pct,
                gps_ok=self.gps_ok,
                satellites=s.satellites,
            )

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1e3) & 0xFFFFFFFF
