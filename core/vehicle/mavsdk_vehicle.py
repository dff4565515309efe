"""A MAVLink drone behind MAVSDK 4 (the native binding) as the step loop's ``Vehicle``.

Each executed action becomes a body-frame waypoint increment (``core.sim.kinematics``
with the field's step sizes, after the action switches), sent as an offboard position
setpoint in local NED; ``execute`` waits until the setpoint is reached (or a timeout) and
reports the reached pose. It never moves without a 3-D GPS fix and enough satellites,
never sends a setpoint its geofence refuses, and answers a rejected or timed-out command
with a hold and a failsafe event. Its telemetry streams are wired by
``core.vehicle.mavsdk_telemetry``.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from core.actions import Action, effective_action
from core.runner.gate import HOLD_ESTOP
from core.runner.types import Execution, VehiclePose
from core.sim.kinematics import Pose, apply_action, wrap_angle
from core.vehicle.config import VehicleConfig
from core.vehicle.events import FailsafeEvent, FailsafeKind, FailsafeResponse
from core.vehicle.geo import pose_to_ned
from core.vehicle.mavsdk_telemetry import route_mavsdk_logs, subscribe_telemetry
from core.vehicle.telemetry import FIX_3D, Telemetry, TelemetryCache

# MAVSDK's connection URLs (4.x): udpin:// listens, udpout:// sends, tcpin:// / tcpout://,
# serial:// (serial:///dev/ttyUSB0:57600).
URL_SCHEMES = ("udpin://", "udpout://", "tcpin://", "tcpout://", "tcp://", "udp://", "serial://")


class VehicleLinkError(RuntimeError):
    """The vehicle could not be reached (bad URL, nothing answering, link gone)."""


class PreflightError(RuntimeError):
    """A pre-flight check failed; ``reasons`` says which."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("pre-flight checks failed: " + "; ".join(reasons))
        self.reasons = reasons


class CommandFailedError(RuntimeError):
    """The autopilot rejected a command or did not carry it out in time."""


class PoseFence(Protocol):
    """A geofence on local ENU poses (``core.vehicle.failsafes``)."""

    def check(self, pose: VehiclePose) -> str | None:
        """Why ``pose`` is outside the fence, or None when it is inside."""
        ...


def check_url(url: str) -> str:
    """``url`` if MAVSDK can open it, else a ``VehicleLinkError`` naming the accepted forms."""
    if not isinstance(url, str) or not url.startswith(URL_SCHEMES) or "://" not in url[:10]:
        raise VehicleLinkError(
            f"unsupported vehicle URL {url!r}: use udpin://HOST:PORT (listen), "
            "udpout://HOST:PORT, tcpout://HOST:PORT or serial:///dev/ttyX:BAUD"
        )
    return url


class MavsdkVehicle:
    """One autopilot reached through MAVSDK; use ``MavsdkVehicle.connect(url)``.

    Pose and setpoints are local ENU (``core.vehicle.geo``): the autopilot's local NED
    frame turned to the loop's convention.
    """

    def __init__(
        self,
        sdk: Any,
        system: Any,
        config: VehicleConfig,
        *,
        url: str,
        fence: PoseFence | None = None,
        on_event: Callable[[FailsafeEvent], None] | None = None,
    ) -> None:
        from mavsdk.plugins.action import Action as ActionPlugin
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry as TelemetryPlugin

        self.url = url
        self.config = config
        self.fence = fence
        self.on_event = on_event
        self.events: list[FailsafeEvent] = []
        self.telemetry = TelemetryCache()
        self._sdk = sdk
        self._system = system
        self._sysid = system.get_system_id()
        self._action = ActionPlugin(system)
        self._offboard = Offboard(system)
        self._tel = TelemetryPlugin(system)
        self._direct = MavlinkDirect(system)
        self._target: VehiclePose | None = None  # last setpoint (None: not in offboard)
        self._t = 0
        self._holds = 0  # hold, land and RTL commands so far: each ends the wait for a setpoint
        self._lock = threading.Lock()  # one command at a time (loop vs. failsafes)
        self._descending = False  # landing or returning home (commanded here)
        subscribe_telemetry(self.telemetry, self._tel, self._direct, self._sysid)

    # --------------------------------------------------------------- connecting
    @classmethod
    def connect(
        cls,
        url: str,
        config: VehicleConfig | None = None,
        *,
        fence: PoseFence | None = None,
        on_event: Callable[[FailsafeEvent], None] | None = None,
    ) -> MavsdkVehicle:
        """Open ``url`` and wait up to ``config.connect_timeout_s`` for an autopilot."""
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

        route_mavsdk_logs()
        config = config or VehicleConfig()
        check_url(url)
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = sdk.add_any_connection(url)
        if result != ConnectionResult.SUCCESS:
            sdk.destroy()
            raise VehicleLinkError(f"cannot open {url}: {ConnectionResult(result).name}")
        system = sdk.first_autopilot(config.connect_timeout_s)
        if system is None:
            sdk.destroy()
            raise VehicleLinkError(
                f"no autopilot answered on {url} within {config.connect_timeout_s:g} s"
                " (is it powered, is the URL's direction right: udpin:// listens for it)"
            )
        vehicle = cls(sdk, system, config, url=url, fence=fence, on_event=on_event)
        # The first position and GPS report make pre-flight checks meaningful; a missing
        # GPS report is left for the pre-flight checks to name.
        ready = vehicle.telemetry.wait_for(
            lambda s: s.pose is not None and s.gps_reported, config.connect_timeout_s
        )
        if vehicle.telemetry.get().pose is None:
            vehicle.close()
            raise VehicleLinkError(f"the autopilot on {url} sends no local position")
        del ready
        return vehicle

    def close(self) -> None:
        """Release MAVSDK (idempotent); the autopilot keeps its current mode."""
        sdk, self._sdk = self._sdk, None
        if sdk is not None:
            sdk.destroy()

    def __enter__(self) -> MavsdkVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- state
    @property
    def pose(self) -> VehiclePose | None:
        """The latest local ENU pose."""
        return self.telemetry.get().pose

    def link_alive(self, now: float | None = None) -> bool:
        """A heartbeat arrived within ``config.link_timeout_s``."""
        return self.telemetry.get().heartbeat_age_s(now) <= self.config.link_timeout_s

    def gps_problems(self, snap: Telemetry | None = None) -> list[str]:
        """Why the GPS does not allow flight (empty when it does)."""
        snap = snap or self.telemetry.get()
        problems = []
        if snap.gps_fix < FIX_3D:
            problems.append(f"no 3-D GPS fix (fix: {snap.gps_fix_name})")
        if snap.satellites < self.config.min_satellites:
            problems.append(f"{snap.satellites} satellites < {self.config.min_satellites} required")
        return problems

    def preflight(self) -> list[str]:
        """Every reason not to take off now (empty when clear)."""
        snap = self.telemetry.get()
        problems = [] if self.link_alive() else ["no heartbeat from the autopilot"]
        problems += self.gps_problems(snap)
        if snap.pose is None:
            problems.append("no local position")
        if math.isfinite(snap.battery_pct) and snap.battery_pct < 20.0:
            problems.append(f"battery at {snap.battery_pct:.0f} %")
        return problems

    # ------------------------------------------------------------- flying
    def arm_and_takeoff(self, altitude_m: float | None = None) -> VehiclePose:
        """Pre-flight checks, arm, climb to ``altitude_m`` and enter offboard hover there;
        the hover setpoint."""
        problems = self.preflight()
        if problems:
            raise PreflightError(problems)
        from mavsdk.plugins.action import ActionError

        altitude = float(altitude_m if altitude_m is not None else self.config.takeoff_altitude_m)
        with self._lock:
            try:
                self._action.set_takeoff_altitude(altitude)
                self._action.arm()
                self._action.takeoff()
            except ActionError as exc:
                raise CommandFailedError(f"takeoff refused by the autopilot: {exc}") from exc
        # Unlocked while climbing, so that a hold (e-stop) is not kept waiting; the climb
        # gets a second of allowance per metre on top of one step's timeout.
        reached = self.telemetry.wait_for(
            lambda s: (
                s.pose is not None
                and abs(s.pose.z_m - altitude) <= self.config.position_tolerance_m
            ),
            self.config.reach_timeout_s + altitude,
        )
        if reached is None or reached.pose is None:
            raise CommandFailedError(f"takeoff to {altitude:g} m not reached in time")
        p = reached.pose
        # Hover at the commanded altitude, not wherever the tolerance let the climb stop;
        # the hover setpoint is what the first step's waypoint is planned from.
        hover = VehiclePose(p.x_m, p.y_m, altitude, p.yaw_rad)
        with self._lock:
            self._start_offboard(hover)
        return hover

    def _start_offboard(self, at: VehiclePose) -> None:
        from mavsdk.plugins.offboard import OffboardError

        self._descending = False
        # PX4 only enters offboard while setpoints stream: send one first.
        self._send_setpoint(at)
        try:
            self._offboard.start()
        except OffboardError as exc:
            self._target = None
            raise CommandFailedError(f"offboard refused: {exc}") from exc

    def _send_setpoint(self, pose: VehiclePose) -> None:
        from mavsdk.plugins.offboard import PositionNedYaw

        n = pose_to_ned(pose)
        self._offboard.set_position_ned(PositionNedYaw(n.north_m, n.east_m, n.down_m, n.yaw_deg))
        self._target = pose

    def plan(self, action: Action) -> VehiclePose:
        """Where ``action`` would take the vehicle (from the held setpoint, else the pose)."""
        base = self._target or self.pose
        if base is None:
            raise VehicleLinkError("no position known yet")
        eff = effective_action(action, self.config.switches)
        p = apply_action(
            Pose(base.x_m, base.y_m, base.z_m, base.yaw_rad), eff, self.config.step_sizes
        )
        return VehiclePose(p.x, p.y, p.z, p.yaw)

    def refusal(self, action: Action) -> tuple[FailsafeKind, str] | None:
        """Why ``action`` must not be sent now (GPS, link, geofence), or None."""
        snap = self.telemetry.get()
        gps = self.gps_problems(snap)
        if gps:
            return FailsafeKind.NO_GPS, "; ".join(gps)
        if not self.link_alive():
            return FailsafeKind.LINK_LOSS, "no heartbeat from the autopilot"
        if self.fence is not None:
            why = self.fence.check(self.plan(action))
            if why is not None:
                return FailsafeKind.GEOFENCE, why
        return None

    def execute(self, action: Action) -> Execution:
        """Send the waypoint of ``action`` and wait until it is reached (or fail safe)."""
        t, self._t = self._t, self._t + 1
        refused = self.refusal(action)
        if refused is not None:
            kind, why = refused
            self._emit(
                FailsafeEvent(
                    kind, why, FailsafeResponse.REFUSE, t=t, detail={"action": list(action)}
                )
            )
            return self._outcome(t, reached=False, info={"refused": why, "failsafe": kind.value})
        target = self.plan(action)
        started, holds = time.monotonic(), self._holds
        try:
            with self._lock:
                if self._target is None:  # after a hold or an RTL: offboard again
                    self._start_offboard(self.pose or target)
                self._send_setpoint(target)
            sent = time.monotonic()
            reached = self._wait_reached(target, self.config.reach_timeout_s, holds)
        except CommandFailedError as exc:
            self._fail(t, FailsafeKind.COMMAND_REJECTED, str(exc))
            return self._outcome(t, reached=False, info={"command_failed": str(exc)})
        if self._holds != holds:  # a failsafe or an e-stop held it mid-step: not a failure
            return self._outcome(
                t, reached=False, info={"held": True, "target": _pose_dict(target)}
            )
        if not reached:
            why = f"setpoint not reached within {self.config.reach_timeout_s:g} s"
            self._fail(t, FailsafeKind.COMMAND_TIMEOUT, why)
            return self._outcome(t, reached=False, info={"command_failed": why})
        info = {
            "sent_at": sent,
            "elapsed_s": time.monotonic() - started,
            "target": _pose_dict(target),
        }
        return self._outcome(t, reached=True, info=info)

    def _wait_reached(self, target: VehiclePose, timeout_s: float, holds: int) -> bool:
        tol_m, tol_yaw = (
            self.config.position_tolerance_m,
            math.radians(self.config.yaw_tolerance_deg),
        )

        def at_target(s: Telemetry) -> bool:
            if self._holds != holds:
                return True  # stop waiting: the vehicle was told to hold
            p = s.pose
            if p is None:
                return False
            d = math.dist((p.x_m, p.y_m, p.z_m), (target.x_m, target.y_m, target.z_m))
            return d <= tol_m and abs(wrap_angle(p.yaw_rad - target.yaw_rad)) <= tol_yaw

        return self.telemetry.wait_for(at_target, timeout_s) is not None

    def _outcome(self, t: int, *, reached: bool, info: dict[str, Any]) -> Execution:
        snap = self.telemetry.get()
        info = {"reached": reached, "telemetry": snap.as_dict(), **info}
        # A real flight has no reward and no simulator ending; the sortie ends it.
        return Execution(
            reward=None,
            terminated=False,
            truncated=False,
            end_reason=None,
            pose=snap.pose,
            info=info,
        )

    def _fail(self, t: int, kind: FailsafeKind, why: str) -> None:
        self.hold(why)
        self._emit(FailsafeEvent(kind, why, FailsafeResponse.HOLD, t=t, pause=True))

    def _emit(self, event: FailsafeEvent) -> None:
        self.events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    # ------------------------------------------------------- hold, land, RTL
    def hold(self, reason: str) -> None:
        """Hover in place (PX4 HOLD); a no-op while already holding; never raises.

        While landing or returning home only an e-stop holds: the sortie pausing for the
        landing (or a failsafe) must not stop the descent it asked for.
        """
        from mavsdk.plugins.action import ActionError

        self._holds += 1
        if self._descending and reason != HOLD_ESTOP:
            return
        if self._target is None and self.telemetry.get().flight_mode == "HOLD":
            return
        with self._lock:
            if self._descending and reason != HOLD_ESTOP:
                return  # a landing was commanded while this hold waited for the lock
            self._target = None
            self._descending = False
            # Unreachable: the link-loss failsafe reports it, and PX4 holds on its own.
            with contextlib.suppress(ActionError, RuntimeError):
                self._action.hold()

    def land(self) -> None:
        """Land where it is (PX4 LAND); the autopilot disarms on touchdown."""
        self._mode_command("land", self._action.land)

    def return_to_launch(self) -> None:
        """Fly home and land (PX4 RTL)."""
        self._mode_command("return to launch", self._action.return_to_launch)

    def _mode_command(self, name: str, command: Callable[[], Any]) -> None:
        from mavsdk.plugins.action import ActionError

        self._holds += 1  # like a hold, it ends a step's wait for its setpoint
        with self._lock:
            self._target = None
            try:
                command()
                self._descending = True
            except ActionError as exc:
                raise CommandFailedError(f"{name} refused by the autopilot: {exc}") from exc

    def wait_landed(self, timeout_s: float) -> bool:
        """Wait until the autopilot is disarmed on the ground."""
        return (
            self.telemetry.wait_for(lambda s: not s.armed and not s.in_air, timeout_s) is not None
        )


def _pose_dict(p: VehiclePose) -> dict[str, float]:
    return {"x": p.x_m, "y": p.y_m, "z": p.z_m, "yaw": p.yaw_rad}
