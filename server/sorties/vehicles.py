"""Sorties on a MAVLink vehicle: the link opened, the drone airborne, failsafes wired in.

``spar serve --vehicle mavlink --url udpin://0.0.0.0:14540 --video rtsp://...`` flies a
real autopilot; ``--vehicle mavlink-sim`` starts the MAVLink vehicle simulator in this
process for each sortie, so the whole MAVLink path flies without hardware. The step loop
is the same as for the simulator; what changes is the vehicle and frame source
(``core.vehicle.open_vehicle``), the segmenter (OpenCV's on real video), and a
``FailsafeGuard`` around the decision gate, whose events land in the store as failsafe
events and pause the sortie when they must. The vehicle waits on the ground until an
admin or the controlling overseer commands the take-off (after the pre-flight checks);
landing is a command too. A watchdog publishes the telemetry to the console and, in the
air, checks the link and the battery between steps, so a link lost while the overseer
thinks is seen at once.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.perception.water_segmenter import OpenCvWaterSegmenter, WaterSegmenterParams
from core.runner import DecisionGate, GroundTruthSegmenter
from core.runner.interfaces import Segmenter
from core.runner.types import VehiclePose
from core.vehicle import (
    FailsafeConfig,
    FailsafeEvent,
    FailsafeGuard,
    SimSettings,
    VehicleConfig,
    VehicleLink,
    open_vehicle,
)
from core.vehicle.failsafes import PoseFence
from core.vehicle.sites import SiteGeometry
from server.settings import ServerSettings

log = logging.getLogger(__name__)

WATCHDOG_PERIOD_S = 0.25
LAND_TIMEOUT_S = 120.0
TELEMETRY_CATCH_UP_S = 3.0


@dataclass(frozen=True)
class MavlinkSettings:
    """How the server reaches its vehicle (from ``ServerSettings``)."""

    kind: str  # "mavlink" or "mavlink-sim"
    url: str | None = None  # mavlink: the autopilot's URL; mavlink-sim: its loopback port
    video: str | int | None = None  # mavlink: the camera stream or device index
    takeoff_altitude_m: float = 8.0
    min_satellites: int = 9  # pre-flight: no take-off (and no step) with fewer
    fence: PoseFence | None = None  # mavlink: the site's corridor (``spar sites import``)
    site: str | None = None  # mavlink: the imported site's name (the sortie's scenario)
    site_geometry: SiteGeometry | None = None  # mavlink: the site (its river on the map)


class FlightCommandError(Exception):
    """A take-off or landing the flight's state does not allow now (the reason says why)."""


@dataclass
class MavlinkFlight:
    """One sortie's vehicle link, its guard and watchdog; on the ground until ``take_off``.

    The failsafes watch only while airborne (a vehicle on the ground has nothing to hold);
    the telemetry reaches the console from the moment the link is open.
    """

    link: VehicleLink
    guard: FailsafeGuard
    segmenter: Segmenter
    _took_off: bool = False
    _busy: threading.Lock = field(default_factory=threading.Lock)  # take-off or landing
    _stop: threading.Event = field(default_factory=threading.Event)
    _watchdog: threading.Thread | None = None

    @property
    def airborne(self) -> bool:
        """Took off through ``take_off`` and still flying: an RTL's touchdown (the
        autopilot disarms) ends it, as does ``land``."""
        snap = self.link.vehicle.telemetry.get()
        return self._took_off and (snap.in_air or snap.armed)

    def status(self) -> dict[str, Any]:
        """The ``telemetry`` message: the snapshot, airborne, and what forbids a take-off."""
        vehicle = self.link.vehicle
        return {
            "type": "telemetry",
            **vehicle.telemetry.get().as_dict(),
            "link_alive": vehicle.link_alive(),
            "airborne": self.airborne,
            "busy": self._busy.locked(),
            "preflight": vehicle.preflight(),
            "min_satellites": vehicle.config.min_satellites,
        }

    def grounded_reason(self) -> str | None:
        """Why steps cannot fly now (start / resume refused), or None when airborne."""
        if self.airborne:
            return None
        if self.link.vehicle.telemetry.get().in_air:
            return "the vehicle is landing (or hovering after an e-stop stopped its landing)"
        return "the vehicle is on the ground; take off first"

    def take_off(self) -> VehiclePose:
        """Pre-flight checks, arm, climb and hover in offboard (``PreflightError``,
        ``CommandFailedError`` or ``FlightCommandError`` with the reason otherwise)."""
        if not self._busy.acquire(blocking=False):
            raise FlightCommandError("a take-off or landing is in progress")
        try:
            if self.airborne:
                raise FlightCommandError("the vehicle is already airborne")
            if self.link.vehicle.telemetry.get().in_air:
                raise FlightCommandError(
                    "the vehicle is still in the air after a landing was commanded: land it"
                    " (or wait for the touchdown), then take off"
                )
            vehicle = self.link.vehicle
            pose = vehicle.arm_and_takeoff()
            # At altitude; the armed and landed-state reports (1 and 4 Hz) may lag behind
            # the position: what the console shows must agree before this returns.
            vehicle.telemetry.wait_for(lambda s: s.armed and s.in_air, TELEMETRY_CATCH_UP_S)
            self._took_off = True
            return pose
        finally:
            self._busy.release()

    def land(self) -> None:
        """Land where it is (the autopilot disarms on touchdown); returns once accepted."""
        if not self._busy.acquire(blocking=False):
            raise FlightCommandError("a take-off or landing is in progress")
        try:
            # In the air without a take-off of ours: a landing stopped by an e-stop (it
            # hovers) must be resumable; on the ground there is nothing to land.
            if not self._took_off and not self.link.vehicle.telemetry.get().in_air:
                raise FlightCommandError("the vehicle is on the ground: nothing to land")
            self.link.vehicle.land()
            self._took_off = False  # the failsafes stop watching: a landing is no hazard
        finally:
            self._busy.release()

    def watch(
        self, current_t: Callable[[], int], publish: Callable[[dict[str, Any]], None]
    ) -> None:
        """Every ``WATCHDOG_PERIOD_S`` until ``close``: publish the telemetry and, while
        airborne, check the failsafes."""

        def run() -> None:
            while not self._stop.wait(WATCHDOG_PERIOD_S):
                try:
                    if self.airborne:
                        self.guard.check(current_t())
                    publish(self.status())
                except Exception:  # a watchdog that dies would leave nobody watching
                    log.exception("failsafe watchdog check failed")

        self._watchdog = threading.Thread(target=run, name="failsafe-watchdog", daemon=True)
        self._watchdog.start()

    def close(self) -> None:
        """Stop watching, land (when still flying and reachable) and disconnect."""
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(timeout=2.0)
        vehicle = self.link.vehicle
        try:
            snap = vehicle.telemetry.get()
            if snap.in_air and vehicle.link_alive():
                if snap.flight_mode != "LAND":
                    vehicle.land()
                vehicle.wait_landed(LAND_TIMEOUT_S)
        except Exception:  # landing is tried; the link is closed whatever happens
            log.exception("the vehicle did not land cleanly")
        finally:
            self.link.close()


def free_udp_port() -> int:
    """A loopback UDP port nobody uses now (for an in-process vehicle simulator)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_flight(
    settings: MavlinkSettings,
    *,
    gate: DecisionGate,
    preset: str,
    river_seed: int,
    ic_seed: int,
    segmenter_params: WaterSegmenterParams,
    on_event: Callable[[FailsafeEvent], None],
) -> MavlinkFlight:
    """Connect and wrap ``gate`` in the failsafes; the vehicle stays on the ground.

    The simulator's camera comes with its ground truth; real video is segmented by the
    OpenCV water segmenter with ``segmenter_params``.
    """
    config = VehicleConfig(
        takeoff_altitude_m=settings.takeoff_altitude_m, min_satellites=settings.min_satellites
    )
    if settings.kind == "mavlink-sim":
        sim = SimSettings(preset=preset, river_seed=river_seed, ic_seed=ic_seed)
        port = settings.url or str(free_udp_port())
        link = open_vehicle(f"mavlink-sim:{port}", config, sim_settings=sim)
    else:
        if settings.url is None:
            raise ValueError("--vehicle mavlink needs --url (e.g. udpin://0.0.0.0:14540)")
        link = open_vehicle(settings.url, config, video=settings.video, fence=settings.fence)
    try:
        guard = FailsafeGuard(gate, link.vehicle, fence=link.fence, config=FailsafeConfig())
        guard.on_event = on_event
        link.vehicle.on_event = guard.notify
        segmenter: Segmenter = (
            GroundTruthSegmenter()
            if link.sim is not None
            else OpenCvWaterSegmenter(segmenter_params)
        )
    except Exception:
        link.close()
        raise
    return MavlinkFlight(link, guard, segmenter)


def mavlink_settings(settings: ServerSettings) -> MavlinkSettings | None:
    """The server's MAVLink vehicle (None: sorties fly the built-in simulator)."""
    if settings.vehicle == "sim":
        return None
    if settings.vehicle == "mavlink" and (settings.vehicle_url is None or settings.video is None):
        raise ValueError("--vehicle mavlink needs --url (the autopilot) and --video (its camera)")
    port = settings.vehicle_url
    if settings.vehicle == "mavlink-sim" and port is not None and not _is_port(port):
        raise ValueError(f"mavlink-sim: --url is the simulator's UDP port, got {port!r}")
    video: str | int | None = settings.video
    if isinstance(video, str) and video.isdigit():
        video = int(video)  # a capture device index
    site = imported_site(settings.data_dir, settings.site)
    return MavlinkSettings(
        kind=settings.vehicle,
        url=settings.vehicle_url,
        video=video,
        takeoff_altitude_m=settings.takeoff_altitude_m,
        min_satellites=settings.min_satellites,
        fence=site.fence() if site is not None else None,
        site=settings.site,
        site_geometry=site,
    )


def _is_port(text: str) -> bool:
    return text.isdigit() and 0 < int(text) < 65536


def imported_site(data_dir: Path, site: str | None) -> SiteGeometry | None:
    """An imported site (``spar sites import``), if one is named: its corridor is the
    geofence, its river is drawn on the map."""
    if site is None:
        return None
    from server.sites import load_site

    try:
        return load_site(data_dir, site)
    except FileNotFoundError:
        raise ValueError(f"no imported site {site!r} (spar sites import FILE)") from None
