"""``MapObserver``: draws a sortie's loop on the map as it flies (attach it to a ``StepLoop``)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from core.runner.observers import LoopObserver
from core.runner.types import Execution, Frame, LoopStep, Proposal
from core.sim import RiverEnv
from core.sim.corridor import limits_from_degrees
from core.vehicle.sites import SiteGeometry
from server.map.geometry import site_geometry
from server.map.scene import MapServer
from server.map.sortie_scene import FpvCamera

log = logging.getLogger(__name__)

FPV_MAX_HZ = 5.0  # FPV frames reach the map at most this often; poses every step


class MapObserver(LoopObserver):
    """Moves the drone and extends the trajectory of ``sortie_id`` as its loop flies.

    The sortie must already be on the map (``MapServer.add_sortie``). The FPV image is
    sent at most ``fpv_max_hz`` times a second (0: never), because rendering and
    encoding it costs more than the rest of the update; a view held back is sent when
    the loop holds, so a step waiting for its decision shows its own view. A failing
    map is logged, never raised: the map only watches, and must not stop a flight.
    """

    def __init__(
        self,
        map_server: MapServer,
        sortie_id: int | str,
        *,
        fpv_max_hz: float = FPV_MAX_HZ,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not fpv_max_hz >= 0:
            raise ValueError(f"fpv_max_hz must be >= 0, got {fpv_max_hz}")
        self.map = map_server
        self.sortie_id = sortie_id
        self.fpv_max_hz = float(fpv_max_hz)
        self._clock = clock
        self._last_fpv: float | None = None
        self._skipped: Frame | None = None  # the newest frame the throttle held back
        self.failures = 0
        self.fpv_sent = 0

    def on_start(self, frame: Frame, obs: object) -> None:
        """Place the drone at the start pose, with its first FPV image."""
        self._show(frame)

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        """Show the view the overseer is deciding on (when an FPV update is due)."""
        self._show(frame)

    def on_hold(self, t: int, reason: str) -> None:
        """The loop waits: show the proposal's view if the throttle held it back."""
        if self._skipped is not None:
            self._show(self._skipped)

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """Draw where the step took the drone, coloured by who chose it; end it when done."""
        pose = execution.pose
        if pose is None:
            return
        intervened, done = step.decision.intervened, execution.done

        def draw() -> None:
            self.map.add_step(self.sortie_id, pose, intervened, done)
            self.map.update_drone(self.sortie_id, pose)
            if done:
                self.map.end_sortie(self.sortie_id)

        self._safely(draw)

    def on_end(self, reason: str | None) -> None:
        """Stopped, e-stopped for good or shut down: the map says it ended too."""
        self._safely(lambda: self.map.end_sortie(self.sortie_id))

    # ------------------------------------------------------------------ helpers
    def _show(self, frame: Frame) -> None:
        pose = frame.pose
        if pose is not None:
            self._safely(lambda: self.map.update_drone(self.sortie_id, pose, self._fpv(frame)))

    def _fpv(self, frame: Frame) -> np.ndarray | None:
        if self.fpv_max_hz == 0 or not frame.has_image:
            return None
        now = self._clock()
        if self._last_fpv is not None and now - self._last_fpv < 1.0 / self.fpv_max_hz:
            self._skipped = frame
            return None
        self._last_fpv, self._skipped = now, None
        self.fpv_sent += 1
        return frame.rgb()

    def _safely(self, draw: Callable[[], None]) -> None:
        try:
            draw()
        except Exception:
            self.failures += 1
            if self.failures == 1:  # once per sortie: a dead map must not flood the log
                log.exception("map update for sortie %s failed", self.sortie_id)


def map_observer_factory(
    map_server: MapServer, *, fpv_max_hz: float = FPV_MAX_HZ
) -> Callable[[int, RiverEnv], list[LoopObserver]]:
    """For the console's sortie manager: ``(sortie_id, env) -> [MapObserver]``.

    Each call draws the sortie's river with its env's corridor and camera (a sortie id
    already on the map is redrawn), then returns the observer to attach to its loop.
    """

    def observers(sortie_id: int, env: RiverEnv) -> list[LoopObserver]:
        cfg = env.config
        limits = limits_from_degrees(
            cfg.altitude_band_m, cfg.yaw_limit_deg, cfg.corridor_width_scale
        )
        if str(sortie_id) in map_server.sortie_ids():
            map_server.remove_sortie(sortie_id)
        map_server.add_sortie(
            sortie_id, env.river, limits=limits, camera=FpvCamera.from_config(cfg)
        )
        return [MapObserver(map_server, sortie_id, fpv_max_hz=fpv_max_hz)]

    return observers


def site_map_observer_factory(
    map_server: MapServer, *, fpv_max_hz: float = FPV_MAX_HZ
) -> Callable[[int, SiteGeometry], list[LoopObserver]]:
    """For sorties flown at an imported site (a real vehicle, ``spar sites import``):
    ``(sortie_id, site) -> [MapObserver]``, the site's river and geofence drawn first."""

    def observers(sortie_id: int, site: SiteGeometry) -> list[LoopObserver]:
        if str(sortie_id) in map_server.sortie_ids():
            map_server.remove_sortie(sortie_id)
        map_server.add_sortie(sortie_id, site_geometry(site))
        return [MapObserver(map_server, sortie_id, fpv_max_hz=fpv_max_hz)]

    return observers
