"""Failsafes between the step loop's decider and a real vehicle.

``FailsafeGuard`` wraps any decider (the browser gate, the scripted overseer): before a
step is offered it holds on link loss (no heartbeat for ``link_timeout_s``), on a lost
GPS fix, after a low battery sent the vehicle home, and after a rejected or timed-out
command (until ``resume``); after the decision it refuses an executed action whose
waypoint would leave the geofence, whether the policy or an override chose it, so the
command is never sent and the step stays open with the reason. Each trip is one
``FailsafeEvent`` (edge-triggered: once per outage), handed to ``on_event`` for the
store (``storage.audit.record_failsafe``) and the console.

The fences: ``RiverCorridorFence`` (a simulator river's corridor) and
``PolygonFence`` (a real site's water polygon in local ENU, ``core.vehicle.sites``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from core.actions import Action
from core.end_reasons import EndReason
from core.queries.types import QueryAsk
from core.runner.interfaces import Decider, DecisionRequest
from core.runner.types import Decision, Hold, VehiclePose
from core.sim.corridor import CorridorLimits, corridor_violation
from core.sim.kinematics import Pose
from core.sim.river import River
from core.vehicle.events import FailsafeEvent, FailsafeKind, FailsafeResponse
from core.vehicle.telemetry import Telemetry, TelemetryCache


class RiverCorridorFence:
    """The simulator's corridor: over the river, within its width, inside the altitude band."""

    def __init__(
        self,
        river: River,
        *,
        altitude_band_m: tuple[float, float] = (1.0, 20.0),
        width_scale: float = 1.0,
    ) -> None:
        self.river = river
        # Heading is the policy's business (an episode ending), not the fence's.
        self.limits = CorridorLimits(
            (float(altitude_band_m[0]), float(altitude_band_m[1])), math.pi, width_scale
        )

    def check(self, pose: VehiclePose) -> str | None:
        """Why ``pose`` leaves the corridor, or None."""
        reason, where = corridor_violation(
            self.river, Pose(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad), self.limits
        )
        if reason is None:
            return None
        if reason is EndReason.OUT_OF_VOLUME_VERTICAL:
            lo, hi = self.limits.altitude_band_m
            return f"altitude {pose.z_m:.1f} m outside the corridor's {lo:g}-{hi:g} m"
        if reason is EndReason.OUT_OF_VOLUME_HORIZONTAL:
            return (
                f"{abs(where.lateral_m):.1f} m off the centre line, beyond the corridor's"
                f" {self.limits.width_scale * where.half_width_m:.1f} m"
                if where.inside_map and 0.0 <= where.s_m <= self.river.length_m
                else "outside the river's extent"
            )
        return f"would hit a bridge ({reason.value})"


class PolygonFence:
    """A water polygon (local ENU metres, (N, 2) east/north) and an altitude band."""

    def __init__(
        self, polygon_m: np.ndarray, *, altitude_band_m: tuple[float, float] = (1.0, 60.0)
    ) -> None:
        poly = np.asarray(polygon_m, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise ValueError(
                f"a fence polygon needs >= 3 (east, north) vertices, got shape {poly.shape}"
            )
        self.polygon_m = poly
        self.altitude_band_m = altitude_band_m

    def contains(self, east_m: float, north_m: float) -> bool:
        """Even-odd rule point-in-polygon."""
        x, y = self.polygon_m[:, 0], self.polygon_m[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        crosses = (y > north_m) != (yn > north_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = x + (north_m - y) * (xn - x) / (yn - y)
        return bool(np.count_nonzero(crosses & (east_m < x_at)) % 2)

    def check(self, pose: VehiclePose) -> str | None:
        """Why ``pose`` leaves the site's water, or None."""
        lo, hi = self.altitude_band_m
        if not lo <= pose.z_m <= hi:
            return f"altitude {pose.z_m:.1f} m outside the site's {lo:g}-{hi:g} m"
        if not self.contains(pose.x_m, pose.y_m):
            return f"({pose.x_m:.1f}, {pose.y_m:.1f}) m is outside the site's water polygon"
        return None


class FencedVehicle(Protocol):
    """What the guard needs of a vehicle (``MavsdkVehicle`` has it)."""

    telemetry: TelemetryCache

    def gps_problems(self, snap: Telemetry | None = None) -> list[str]:
        """Why the GPS forbids flight."""
        ...

    def plan(self, action: Action) -> VehiclePose:
        """Where ``action`` would take the vehicle."""
        ...

    def hold(self, reason: str) -> None:
        """Hover."""
        ...

    def return_to_launch(self) -> None:
        """Fly home and land."""
        ...


class PoseFence(Protocol):
    """A geofence (``RiverCorridorFence``, ``PolygonFence``)."""

    def check(self, pose: VehiclePose) -> str | None:
        """Why ``pose`` is outside, or None."""
        ...


@dataclass(frozen=True)
class FailsafeConfig:
    """Thresholds of the failsafes."""

    link_timeout_s: float = 3.0
    low_battery_pct: float = 25.0

    def __post_init__(self) -> None:
        if not self.link_timeout_s > 0:
            raise ValueError(f"link_timeout_s must be positive, got {self.link_timeout_s}")
        if not 0 <= self.low_battery_pct < 100:
            raise ValueError(f"low_battery_pct must be in [0, 100), got {self.low_battery_pct}")


HOLD_LINK = "link lost"
HOLD_GPS = "no GPS"
HOLD_BATTERY = "low battery: returning to launch"
HOLD_ALERT = "command failed"


class FailsafeGuard:
    """A decider wrapped in the failsafes (implements ``core.runner.interfaces.Decider``).

    Command failures are learnt from the vehicle's own events (``notify``, wired as the
    vehicle's ``on_event``); they latch a hold that only ``resume()`` clears.
    """

    def __init__(
        self,
        inner: Decider,
        vehicle: FencedVehicle,
        *,
        fence: PoseFence | None = None,
        config: FailsafeConfig | None = None,
        on_event: Callable[[FailsafeEvent], None] | None = None,
    ) -> None:
        self.inner = inner
        self.vehicle = vehicle
        self.fence = fence
        self.config = config or FailsafeConfig()
        self.on_event = on_event
        self.events: list[FailsafeEvent] = []
        self._active: set[FailsafeKind] = set()  # conditions currently tripped
        self._alert: str | None = None
        self._returning = False
        self._lock = threading.Lock()
        self._check_lock = threading.RLock()  # the loop and a watchdog both check

    # --------------------------------------------------------------- events
    def notify(self, event: FailsafeEvent) -> None:
        """An event raised elsewhere (the vehicle): recorded, and a failed command latches."""
        if event.kind in (FailsafeKind.COMMAND_REJECTED, FailsafeKind.COMMAND_TIMEOUT):
            self._alert = event.reason
        self._emit(event)

    def _emit(self, event: FailsafeEvent) -> None:
        with self._lock:
            self.events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    def resume(self) -> None:
        """The overseer acknowledged a failed command: steps are offered again."""
        self._alert = None

    # -------------------------------------------------------------- checks
    def check(self, t: int | None = None) -> str | None:
        """Trip what is tripped now; the hold reason, or None when flying is allowed.

        Also usable from a watchdog thread while the loop waits for a decision.
        """
        with self._check_lock:
            return self._check(t)

    def _check(self, t: int | None) -> str | None:
        snap = self.vehicle.telemetry.get()
        age = snap.heartbeat_age_s()
        if self._trip(
            FailsafeKind.LINK_LOSS,
            age > self.config.link_timeout_s,
            t,
            f"no heartbeat for {age:.1f} s (limit {self.config.link_timeout_s:g} s)",
            FailsafeResponse.HOLD,
        ):
            self.vehicle.hold(HOLD_LINK)  # reaches the vehicle only if the link is half-up
        if FailsafeKind.LINK_LOSS in self._active:
            return f"{HOLD_LINK}: no heartbeat for {age:.1f} s"
        battery_low = (
            math.isfinite(snap.battery_pct) and snap.battery_pct < self.config.low_battery_pct
        )
        if (
            self._trip(
                FailsafeKind.LOW_BATTERY,
                battery_low,
                t,
                f"battery at {snap.battery_pct:.0f} % < {self.config.low_battery_pct:g} %",
                FailsafeResponse.RETURN_TO_LAUNCH,
            )
            and not self._returning
        ):
            self._returning = True
            try:
                self.vehicle.return_to_launch()
            except RuntimeError as exc:  # refused: hold where it is and say so
                self.vehicle.hold(HOLD_BATTERY)
                self._emit(
                    FailsafeEvent(
                        FailsafeKind.COMMAND_REJECTED,
                        str(exc),
                        FailsafeResponse.HOLD,
                        t=t,
                        pause=True,
                    )
                )
        if self._returning:
            return HOLD_BATTERY  # the sortie is over; nothing else is sent
        gps = self.vehicle.gps_problems(snap)
        if self._trip(FailsafeKind.NO_GPS, bool(gps), t, "; ".join(gps), FailsafeResponse.HOLD):
            self.vehicle.hold(HOLD_GPS)
        if gps:
            return f"{HOLD_GPS}: {'; '.join(gps)}"
        if self._alert is not None:
            return f"{HOLD_ALERT}: {self._alert} (resume to continue)"
        return None

    def _trip(
        self,
        kind: FailsafeKind,
        tripped: bool,
        t: int | None,
        reason: str,
        response: FailsafeResponse,
    ) -> bool:
        """Track one condition; True on its rising edge (the event is emitted then)."""
        if not tripped:
            self._active.discard(kind)
            return False
        if kind in self._active:
            return False
        self._active.add(kind)
        self._emit(FailsafeEvent(kind, reason, response, t=t, pause=True))
        return True

    # ------------------------------------------------------------- deciding
    def decide(self, request: DecisionRequest) -> Decision | Hold:
        """Hold when a failsafe is tripped; else ask the inner decider, then fence its action."""
        held = self.check(request.t)
        if held is not None:
            return Hold(held)
        decision = self.inner.decide(request)
        if isinstance(decision, Hold):
            return decision
        return self.fence_decision(request.t, decision, request.proposal.action)

    def demonstrate(self, request: DecisionRequest, ask: QueryAsk) -> Decision | Hold:
        """A query through the guard: held when a failsafe is tripped; the demonstrated
        motion is fenced like an override (``core.runner.querying.Demonstrator``)."""
        demonstrate = getattr(self.inner, "demonstrate", None)
        if demonstrate is None:
            raise TypeError(f"{type(self.inner).__name__} cannot be asked to demonstrate")
        held = self.check(request.t)
        if held is not None:
            return Hold(held)
        decision = demonstrate(request, ask)
        if isinstance(decision, Hold):
            return decision
        return self.fence_decision(request.t, decision, request.proposal.action)

    def fence_decision(self, t: int, decision: Decision, proposed: Action) -> Decision | Hold:
        """``decision`` if its executed action stays inside the fence, else a refusal hold."""
        if self.fence is None:
            return decision
        executed = decision.human_action if decision.human_action is not None else proposed
        target = self.vehicle.plan(executed)
        why = self.fence.check(target)
        if why is None:
            return decision
        source = (
            "override"
            if decision.intervened
            else "demonstration"
            if decision.demonstrated
            else "policy"
        )
        self._emit(
            FailsafeEvent(
                FailsafeKind.GEOFENCE,
                f"{source} action refused before sending: {why}",
                FailsafeResponse.REFUSE,
                t=t,
                detail={"action": list(executed), "source": source, "target": _pose_list(target)},
            )
        )
        return Hold(f"geofence: {source} action {list(executed)} refused: {why}")


def _pose_list(p: VehiclePose) -> Sequence[float]:
    return [round(p.x_m, 3), round(p.y_m, 3), round(p.z_m, 3), round(p.yaw_rad, 4)]
