"""Sorties on a MAVLink vehicle: the link opened, the drone airborne, failsafes wired in.

``spar serve --vehicle mavlink --url udpin://0.0.0.0:14540 --video rtsp://...`` flies a
real autopilot; ``--vehicle mavlink-sim`` starts the MAVLink vehicle simulator in this
process for each sortie, so the whole MAVLink path flies without hardware. The step loop
is the same as for the simulator; what changes is the vehicle and frame source
(``core.vehicle.open_vehicle``), the segmenter (OpenCV's on real video), and a
``FailsafeGuard`` around the decision gate, whose events land in the store as failsafe
events and pause the sortie when they must. A watchdog checks the link and the battery
between steps too, so a link lost while the overseer thinks is seen at once.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from core.perception.water_segmenter import OpenCvWaterSegmenter, WaterSegmenterParams
from core.runner import DecisionGate, GroundTruthSegmenter
from core.runner.interfaces import Segmenter
from core.runner.types import Frame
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
from server.settings import ServerSettings

log = logging.getLogger(__name__)

VEHICLE_KINDS = ("sim", "mavlink", "mavlink-sim")
WATCHDOG_PERIOD_S = 0.25
LAND_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class MavlinkSettings:
    """How the server reaches its vehicle (from ``ServerSettings``)."""

    kind: str  # "mavlink" or "mavlink-sim"
    url: str | None = None  # mavlink: the autopilot's URL; mavlink-sim: its loopback port
    video: str | int | None = None  # mavlink: the camera stream or device index
    takeoff_altitude_m: float = 8.0
    fence: PoseFence | None = None  # mavlink: the site's corridor (``spar sites import``)
    site: str | None = None  # mavlink: the imported site's name (the sortie's scenario)
    segmenter: WaterSegmenterParams = field(default_factory=WaterSegmenterParams)


@dataclass
class MavlinkFlight:
    """One sortie's vehicle link, in the air, with its guard and watchdog."""

    link: VehicleLink
    guard: FailsafeGuard
    first_frame: Frame
    segmenter: Segmenter
    _stop: threading.Event = field(default_factory=threading.Event)
    _watchdog: threading.Thread | None = None

    def watch(self, current_t: Callable[[], int]) -> None:
        """Check the failsafes every ``WATCHDOG_PERIOD_S`` until ``close``."""

        def run() -> None:
            while not self._stop.wait(WATCHDOG_PERIOD_S):
                try:
                    self.guard.check(current_t())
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
            if vehicle.telemetry.get().in_air and vehicle.link_alive():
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
    on_event: Callable[[FailsafeEvent], None],
) -> MavlinkFlight:
    """Connect, take off after the pre-flight checks, and wrap ``gate`` in the failsafes."""
    config = VehicleConfig(takeoff_altitude_m=settings.takeoff_altitude_m)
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
        link.vehicle.arm_and_takeoff()
        first = link.frames.read()
        segmenter: Segmenter = (
            GroundTruthSegmenter()
            if first.truth_mask is not None
            else OpenCvWaterSegmenter(settings.segmenter)
        )
    except Exception:
        link.close()
        raise
    return MavlinkFlight(link, guard, first, segmenter)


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
    return MavlinkSettings(
        kind=settings.vehicle,
        url=settings.vehicle_url,
        video=video,
        takeoff_altitude_m=settings.takeoff_altitude_m,
        fence=site_fence(settings.data_dir, settings.site),
        site=settings.site,
        segmenter=WaterSegmenterParams.from_dict(dict(settings.segmenter_params)),
    )


def _is_port(text: str) -> bool:
    return text.isdigit() and 0 < int(text) < 65536


def site_fence(data_dir: Path, site: str | None) -> PoseFence | None:
    """The corridor of an imported site (``spar sites import``), if one is named."""
    if site is None:
        return None
    from server.sites import load_site

    try:
        return load_site(data_dir, site).fence()
    except FileNotFoundError:
        raise ValueError(f"no imported site {site!r} (spar sites import FILE)") from None
