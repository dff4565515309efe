"""A MAVLink vehicle simulator: a PX4-speaking autopilot flying the simulator's river.

It answers what MAVSDK asks of a PX4 autopilot on a loopback link (pymavlink): heartbeats,
position / attitude / battery / GPS / landed-state telemetry, arming, takeoff, offboard
position setpoints, mode changes (HOLD, LAND, RTL answered here: MAVSDK's ActionServer
would deny them) and parameters. Its pose lives in the river's local ENU frame (x east,
y north, z up; the local NED origin is the river's origin), so ``frame()`` renders the
first-person view the drone would see at its pose. Faults are injected on command: drop
the link, drain the battery, lose GPS, refuse a command. Every command and every new
setpoint it receives is logged with its arrival time (``log``), for tests and the link
benchmark.

Run on its own: ``python -m core.vehicle --url udpout:127.0.0.1:14540`` (the
vehicle then connects with ``udpin://127.0.0.1:14540``); faults are typed on stdin.
"""

from __future__ import annotations

import math
import select
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from core.runner.types import Frame, VehiclePose
from core.sim import RiverEnv
from core.sim.camera import make_camera
from core.sim.kinematics import Pose, wrap_angle
from core.sim.renderer import render_water_mask
from core.vehicle.geo import GeoOrigin, enu_yaw_to_ned_deg, ned_deg_to_enu_yaw
from core.vehicle.px4_modes import FlightMode, decode_mode, encode_custom_mode

# Commands that can be refused by fault injection, by the name used in ``refuse``.
COMMAND_NAMES = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: "arm",
    mav.MAV_CMD_NAV_TAKEOFF: "takeoff",
    mav.MAV_CMD_NAV_LAND: "land",
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: "rtl",
    mav.MAV_CMD_DO_SET_MODE: "set_mode",
}
OFFBOARD_SETPOINT_TIMEOUT_S = 0.5  # PX4 leaves offboard when setpoints stop this long


@dataclass
class SimSettings:
    """How the simulated vehicle flies and talks."""

    preset: str = "medium"
    river_seed: int = 0
    ic_seed: int = 0
    origin: GeoOrigin = field(default_factory=lambda: GeoOrigin(47.3977, 8.5456, 488.0))
    max_speed_m_s: float = 12.0  # horizontal
    max_climb_m_s: float = 4.0
    max_yaw_rate_deg_s: float = 90.0
    takeoff_altitude_m: float = 8.0
    heartbeat_hz: float = 1.0  # PX4 sends 1 Hz
    telemetry_hz: float = 30.0  # position, attitude
    status_hz: float = 4.0  # battery, GPS, landed state
    tick_hz: float = 100.0  # physics
    battery_drain_pct_per_min: float = 2.0
    satellites: int = 14
    display_size: tuple[int, int] = (640, 480)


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
                self._param_value(name)
            elif kind == "PARAM_REQUEST_READ":
                self._param_value(msg.param_id.rstrip("\x00"))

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
                self._autopilot_version()
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _arm(self, arm: bool) -> int:
        if arm and not self.gps_ok:
            return mav.MAV_RESULT_DENIED  # PX4's pre-arm check: no global position
        if not arm and self._pose.z > 0.2:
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
            self._autopilot_version()
        elif message_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            self._home_position()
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
        if self.armed and self._pose.z > 0.2:
            self.battery_pct = max(0.0, self.battery_pct - s.battery_drain_pct_per_min * dt / 60.0)
        target = self._target
        if target is None or not self.armed:
            return
        p = self._pose
        dx, dy, dz = target.x - p.x, target.y - p.y, target.z - p.z
        dist = math.hypot(dx, dy)
        step = s.max_speed_m_s * dt
        x, y = (
            (target.x, target.y)
            if dist <= step
            else (p.x + dx * step / dist, p.y + dy * step / dist)
        )
        climb = s.max_climb_m_s * dt
        z = target.z if abs(dz) <= climb else p.z + math.copysign(climb, dz)
        dyaw = wrap_angle(target.yaw - p.yaw)
        turn = math.radians(s.max_yaw_rate_deg_s) * dt
        yaw = target.yaw if abs(dyaw) <= turn else wrap_angle(p.yaw + math.copysign(turn, dyaw))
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
        m = self._conn.mav
        if group == "heartbeat":
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            )
            state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
            m.heartbeat_send(
                mav.MAV_TYPE_QUADROTOR,
                mav.MAV_AUTOPILOT_PX4,
                base,
                encode_custom_mode(self.mode),
                state,
            )
        elif group == "fast":
            self._send_position()
        else:
            self._send_status()

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1e3) & 0xFFFFFFFF

    def _send_position(self) -> None:
        m, p, o = self._conn.mav, self._pose, self.settings.origin
        yaw_ned = math.radians(enu_yaw_to_ned_deg(p.yaw))
        m.attitude_send(self._time_boot_ms(), 0.0, 0.0, yaw_ned, 0.0, 0.0, 0.0)
        m.local_position_ned_send(self._time_boot_ms(), p.y, p.x, -p.z, 0.0, 0.0, 0.0)
        if self.gps_ok:
            lat, lon = o.to_geodetic(p.x, p.y)
            hdg = int((math.degrees(yaw_ned) % 360.0) * 100)
            m.global_position_int_send(
                self._time_boot_ms(),
                int(lat * 1e7),
                int(lon * 1e7),
                int((o.alt_m + p.z) * 1e3),
                int(p.z * 1e3),
                0,
                0,
                0,
                hdg,
            )

    def _send_status(self) -> None:
        m, p, o = self._conn.mav, self._pose, self.settings.origin
        sensors = (
            mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mav.MAV_SYS_STATUS_SENSOR_GPS
        )
        healthy = sensors if self.gps_ok else sensors & ~mav.MAV_SYS_STATUS_SENSOR_GPS
        if self.gps_ok:  # PX4 reports its pre-arm checks as passed through this bit
            sensors |= mav.MAV_SYS_STATUS_PREARM_CHECK
            healthy |= mav.MAV_SYS_STATUS_PREARM_CHECK
        voltage_mv = int((13.2 + 3.6 * self.battery_pct / 100.0) * 1000)
        m.sys_status_send(
            sensors,
            sensors,
            healthy,
            100,
            voltage_mv,
            1000,
            int(self.battery_pct),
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
            int(self.battery_pct),
        )
        lat, lon = o.to_geodetic(p.x, p.y)
        fix = mav.GPS_FIX_TYPE_3D_FIX if self.gps_ok else mav.GPS_FIX_TYPE_NO_FIX
        sats = self.settings.satellites if self.gps_ok else 3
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
        landed = mav.MAV_LANDED_STATE_IN_AIR if p.z > 0.2 else mav.MAV_LANDED_STATE_ON_GROUND
        m.extended_sys_state_send(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        self._home_position()

    def _home_position(self) -> None:
        o, h = self.settings.origin, self.home
        lat, lon = o.to_geodetic(h.x, h.y)
        self._conn.mav.home_position_send(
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

    def _autopilot_version(self) -> None:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        )
        self._conn.mav.autopilot_version_send(
            caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
        )

    def _param_value(self, name: str) -> None:
        if name in self._params:
            names = sorted(self._params)
            self._conn.mav.param_value_send(
                name.encode(),
                self._params[name],
                mav.MAV_PARAM_TYPE_REAL32,
                len(names),
                names.index(name),
            )


def _apply_fault(sim: MavlinkVehicleSim, line: str) -> str:
    """One stdin fault command: ``drop-link S``, ``restore-link``, ``drain-battery PCT``,
    ``lose-gps``, ``regain-gps``, ``refuse CMD``, ``accept CMD``, ``pose``."""
    words = line.split()
    if not words:
        return ""
    verb, args = words[0], words[1:]
    actions: dict[str, Callable[[], object]] = {
        "drop-link": lambda: sim.drop_link(float(args[0])),
        "restore-link": sim.restore_link,
        "drain-battery": lambda: sim.drain_battery(float(args[0])),
        "lose-gps": lambda: sim.lose_gps(True),
        "regain-gps": lambda: sim.lose_gps(False),
        "refuse": lambda: sim.refuse(args[0]),
        "accept": lambda: sim.refuse(args[0], refused=False),
        "pose": lambda: None,
    }
    if verb not in actions:
        return f"unknown fault {verb!r}; one of: {', '.join(actions)}"
    try:
        actions[verb]()
    except (IndexError, ValueError) as exc:
        return f"{verb}: bad argument ({exc})"
    p = sim.pose
    where = f"x={p.x_m:.1f} y={p.y_m:.1f} z={p.z_m:.1f}"
    return f"ok {verb}; pose {where} mode={sim.mode} armed={sim.armed}"


class _TerminatedError(Exception):
    """SIGTERM arrived."""


def _terminate(*_: object) -> None:
    raise _TerminatedError


def main(argv: list[str] | None = None) -> int:
    """Run the simulator in the foreground until stdin closes, SIGTERM or Ctrl-C."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m core.vehicle", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--url", default="udpout:127.0.0.1:14540", help="pymavlink endpoint")
    parser.add_argument("--preset", default="medium")
    parser.add_argument("--river-seed", type=int, default=0)
    parser.add_argument("--ic-seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=12.0, help="max horizontal speed, m/s")
    parser.add_argument(
        "--video-port", type=int, default=0, help="serve the FPV as MJPEG on this port (0: off)"
    )
    parser.add_argument("--video-host", default="127.0.0.1", help="address of the FPV stream")
    parser.add_argument(
        "--no-stdin", action="store_true", help="no faults on stdin: run until SIGTERM / Ctrl-C"
    )
    parser.add_argument(
        "--log",
        default=None,
        help="append every command, mode change and new setpoint received to this file"
        " (JSON lines: kind, received_at, detail)",
    )
    args = parser.parse_args(argv)
    settings = SimSettings(
        preset=args.preset,
        river_seed=args.river_seed,
        ic_seed=args.ic_seed,
        max_speed_m_s=args.speed,
    )
    signal.signal(signal.SIGTERM, _terminate)  # interrupts a blocking stdin read too
    try:
        log_file = open(args.log, "a", buffering=1) if args.log else None  # noqa: SIM115
    except OSError as exc:
        parser.error(f"--log: cannot write {args.log}: {exc.strerror}")
    sim = MavlinkVehicleSim(args.url, settings)
    if log_file is not None:
        sim.on_event = lambda e: _log_line(log_file, e)
    with sim:
        stream = None
        if args.video_port:
            from core.vehicle.fpv_stream import FpvStreamServer

            stream = FpvStreamServer(
                lambda: sim.frame().rgb(), host=args.video_host, port=args.video_port
            ).start()
            print(f"FPV stream on {stream.url}", flush=True)
        print(
            f"vehicle simulator on {args.url}; faults on stdin (drop-link S, drain-battery PCT,"
            " lose-gps, refuse CMD, ...); Ctrl-C stops it",
            flush=True,
        )
        try:
            if args.no_stdin:
                while True:
                    time.sleep(3600)
            for line in sys.stdin:
                reply = _apply_fault(sim, line)
                if reply:
                    print(reply, flush=True)
            # stdin closed: whoever drove it (a terminal, a test) is gone; stop with it
            # rather than fly on as an orphan.
        except (KeyboardInterrupt, _TerminatedError):
            pass
        finally:
            if stream is not None:
                stream.stop()
            if log_file is not None:
                log_file.close()
    return 0


def _log_line(out: Any, event: SimEvent) -> None:
    """One received event as a JSON line, flushed at once (a reader follows the file)."""
    import json

    record = {"kind": event.kind, "received_at": event.received_at, "detail": event.detail}
    out.write(json.dumps(record) + "\n")
