"""The live sorties of this server: creating them, finding them, ending them all at shutdown."""

from __future__ import annotations

import asyncio
import contextlib
import copy
import logging
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from core.end_reasons import EndReason
from core.model import RiverNet
from core.perception.water_segmenter import WaterSegmenterParams
from core.runner import DecisionGate, GateMode, LoopObserver, PolicySlot
from core.runner.interfaces import Segmenter
from core.sim import RiverEnv
from core.vehicle import FailsafeEvent
from core.vehicle.sites import SiteGeometry
from server.checkpoint_files import CheckpointFileError, load_registered
from server.segmenter_settings import SegmenterSettings
from server.sorties.hub import SortieHub
from server.sorties.queries import asking, query_planner
from server.sorties.rigs import MavlinkRigBuilder, RigBuilder, SimRigBuilder
from server.sorties.run import SortieRun, SortieSpec, SortieStateError
from server.sorties.store_sink import StoreSink
from server.sorties.vehicles import FlightCommandError, MavlinkFlight, MavlinkSettings
from storage.audit import record_audit, record_failsafe
from storage.checkpoints import active_checkpoint, get_checkpoint
from storage.fleet import (
    get_or_create_sim_scenario,
    get_or_create_site_scenario,
    get_or_create_vehicle,
)
from storage.frames import FrameStore
from storage.recorder import SortieRecorder

log = logging.getLogger(__name__)

__all__ = ["NoCheckpointError", "SortieManager", "TooManySortiesError"]

SIM_VEHICLE_NAME = "sim"
MEDIA_WORKERS = 2  # encoding (CPU) per pool: JPEG for viewers; PNG for the frame store
WRITER_WORKERS = 4  # frame files (I/O: write, fsync, rename)
ObserverFactory = Callable[[int, RiverEnv], Sequence[LoopObserver]]
SiteObserverFactory = Callable[[int, SiteGeometry], Sequence[LoopObserver]]


@dataclass(frozen=True)
class _SortieRows:
    """The ids of the store's rows a new sortie refers to."""

    checkpoint_id: int
    vehicle_kind: str
    vehicle_id: int
    scenario_id: int


class TooManySortiesError(Exception):
    """The server already flies its maximum number of live sorties."""


class NoCheckpointError(Exception):
    """No checkpoint to fly: none is active and none was named."""


class SortieManager:
    """Creates live sorties on the simulator and keeps them until they end."""

    def __init__(
        self,
        *,
        engine: Engine,
        sessions: sessionmaker[Session],
        frames: FrameStore,
        event_loop: asyncio.AbstractEventLoop,
        max_live: int,
        frame_width: int,
        observer_factory: ObserverFactory | None = None,
        vehicle: MavlinkSettings | None = None,
        segmenter_settings: SegmenterSettings | None = None,
        site_observer_factory: SiteObserverFactory | None = None,
        server_id: str | None = None,
    ) -> None:
        self.engine = engine
        self.sessions = sessions
        self.frames = frames
        self.recorder = SortieRecorder(engine, frames)
        self.event_loop = event_loop
        self.max_live = max_live
        self.frame_width = frame_width
        self.observer_factory = observer_factory
        self.site_observer_factory = site_observer_factory  # sorties at an imported site
        # This server's id in the store (``server.ownership``): the owner of its sorties.
        self.server_id = server_id
        # Frame encoding and writing, off the loops' threads (see StoreSink, _Publisher).
        # A decided step's record waits for its PNG, so the store's encoding has its own
        # pool: it never queues behind viewers' JPEGs (of this sortie or another).
        self.store_encoder = ThreadPoolExecutor(
            max_workers=MEDIA_WORKERS, thread_name_prefix="store-encode"
        )
        self.media = ThreadPoolExecutor(max_workers=MEDIA_WORKERS, thread_name_prefix="media")
        self.frame_writer = ThreadPoolExecutor(
            max_workers=WRITER_WORKERS, thread_name_prefix="frame-writer"
        )
        self.vehicle = vehicle  # None: every sortie flies the built-in simulator
        # The OpenCV segmenter's values for new sorties on real video (the admin tunes them).
        self.segmenter_settings = segmenter_settings
        self._flights: dict[int, MavlinkFlight] = {}
        self._runs: dict[int, SortieRun] = {}
        self._nets: dict[int, RiverNet] = {}
        self._lock = threading.Lock()

    # --------------------------------------------------------------- queries
    def get(self, sortie_id: int) -> SortieRun | None:
        """The live (or recently ended, this process) run of a sortie."""
        return self._runs.get(sortie_id)

    def flight(self, sortie_id: int) -> MavlinkFlight | None:
        """The MAVLink link of a sortie (None on the built-in simulator)."""
        return self._flights.get(sortie_id)

    def live_runs(self) -> list[SortieRun]:
        """Runs that have not ended."""
        return [r for r in list(self._runs.values()) if r.live]

    # -------------------------------------------------------------- creation
    def create(
        self,
        spec: SortieSpec,
        *,
        checkpoint_id: int | None,
        creator: tuple[int, str],
    ) -> SortieRun:
        """Open a sortie in the store and prepare its loop (state ``ready``)."""
        with self._lock:
            if len(self.live_runs()) >= self.max_live:
                raise TooManySortiesError(
                    f"this server already flies {self.max_live} live sorties; stop one first"
                )
            rows = self._rows(spec, checkpoint_id)
            spec = replace(spec, vehicle=rows.vehicle_kind)
            net = self._net(rows.checkpoint_id)
            gate = (
                None
                if spec.mode == GateMode.AUTO
                else DecisionGate(
                    spec.mode,
                    decision_timeout_s=spec.decision_timeout_s,
                    veto_window_s=spec.veto_window_s,
                    switches=net.cfg.switches,  # a query offers the motions these fly
                )
            )
            builder = self._rig_builder(spec, gate)
            try:
                sortie_id = self.recorder.start_sortie(
                    vehicle_id=rows.vehicle_id,
                    scenario_id=rows.scenario_id,
                    start_checkpoint_id=rows.checkpoint_id,
                    overseer_id=creator[0],
                    ic_seed=spec.ic_seed,
                    config=self._config(spec, builder.segmenter),
                    owner_server_id=self.server_id,
                )
            except BaseException:
                builder.abandon()
                raise
            planner = query_planner(spec.queries, sortie_id, net.cfg.switches)
            rig = asking(builder.build(sortie_id), planner)
            sink = StoreSink(
                self.recorder,
                self.frames,
                sortie_id,
                frame_width=self.frame_width,
                executor=self.store_encoder,
                writer=self.frame_writer,
            )
            observers = [sink, *self._observers(sortie_id, builder.env)]
            loop = rig.loop(
                PolicySlot(net, rows.checkpoint_id), sink=sink, observers=observers, seed=sortie_id
            )
            run = SortieRun(
                sortie_id=sortie_id,
                spec=spec,
                loop=loop,
                first_frame=rig.first_frame,
                gate=gate,
                hub=SortieHub(self.event_loop),
                media=self.media,
                controller=creator,
                record_event=lambda kind, t, detail: self._event(sortie_id, kind, t, detail),
                record_end=lambda reason, obs, note: self._end(sortie_id, reason, obs, note),
                planner=planner,
            )
            self._runs[sortie_id] = run
            flight = builder.flight
            if flight is not None:
                self._flights[sortie_id] = flight
                flight.watch(lambda: run.loop.t, run.hub.publish_json)
            return run

    def _rows(self, spec: SortieSpec, checkpoint_id: int | None) -> _SortieRows:
        """The store's rows a new sortie refers to: the checkpoint it flies (the one named,
        else the active one), its vehicle and its scenario (created when new)."""
        with self.sessions() as session:
            checkpoint = (
                get_checkpoint(session, checkpoint_id)
                if checkpoint_id is not None
                else active_checkpoint(session)
            )
            if checkpoint is None:
                raise NoCheckpointError("no checkpoint is active: promote one or name one")
            kind = self.vehicle.kind if self.vehicle is not None else SIM_VEHICLE_NAME
            vehicle = get_or_create_vehicle(session, name=kind, kind=kind)
            site = self._site()
            if site is not None:
                scenario = get_or_create_site_scenario(session, site_name=site)
            else:
                scenario = get_or_create_sim_scenario(
                    session, preset=spec.preset, river_seed=spec.river_seed
                )
            return _SortieRows(checkpoint.id, kind, vehicle.id, scenario.id)

    def _rig_builder(self, spec: SortieSpec, gate: DecisionGate | None) -> RigBuilder:
        """The builder of the sortie's rig: the simulator, or this server's MAVLink vehicle
        (its link opened now; refused in auto mode or while it flies another sortie)."""
        if self.vehicle is None:
            return SimRigBuilder(spec, gate)
        if gate is None:
            raise ValueError(
                "auto mode needs the built-in simulator (the scripted overseer plans on its"
                " state); fly a MAVLink vehicle in gate or veto mode"
            )
        if any(self._runs[i].live for i in self._flights):
            raise TooManySortiesError("the MAVLink vehicle is flying another sortie; stop it first")
        params = (
            self.segmenter_settings.get()
            if self.segmenter_settings is not None
            else WaterSegmenterParams()
        )
        return MavlinkRigBuilder(
            self.vehicle, spec, gate, segmenter_params=params, on_failsafe=self._failsafe
        )

    def _observers(self, sortie_id: int, env: RiverEnv | None) -> list[LoopObserver]:
        """The sortie's observers beside its store sink: the map's, drawing its river
        (simulated, or the imported site a real vehicle flies)."""
        if self.observer_factory is not None and env is not None:
            return list(self.observer_factory(sortie_id, env))
        at_site = self.vehicle.site_geometry if self.vehicle is not None else None
        if self.site_observer_factory is not None and env is None and at_site is not None:
            return list(self.site_observer_factory(sortie_id, at_site))
        return []

    def _site(self) -> str | None:
        """The site a real (MAVLink) vehicle flies; None for the simulated rivers."""
        if self.vehicle is None or self.vehicle.kind != "mavlink":
            return None
        return self.vehicle.site or "unnamed site"

    def _config(self, spec: SortieSpec, segmenter: Segmenter) -> dict[str, Any]:
        """The sortie's stored config: the spec and the segmenter with its parameters."""
        config = spec.to_config()
        site = self._site()
        if site is not None:
            # A real vehicle flies a place, not a seeded river: the request's preset and
            # seeds shape nothing it flies, so the sortie names its site.
            config["site"] = site
        params = getattr(segmenter, "params", None)
        config["segmenter"] = {
            "name": segmenter.name,
            "params": params.as_dict() if params is not None else None,
        }
        return config

    # ------------------------------------------------------- MAVLink vehicles
    def take_off(self, sortie_id: int, actor: tuple[int, str]) -> dict[str, Any]:
        """Arm and climb the sortie's vehicle after the pre-flight checks (stored as an
        event); the vehicle's status after it. Raises with the reason when refused."""
        flight = self._live_flight(sortie_id)
        try:
            pose = flight.take_off()
        except Exception as exc:
            self._event(sortie_id, "takeoff_refused", None, {"by": actor[1], "reason": str(exc)})
            raise
        where = {"x": pose.x_m, "y": pose.y_m, "z": pose.z_m, "yaw": pose.yaw_rad}
        self._event(sortie_id, "takeoff", None, {"by": actor[1], "pose": where})
        status = flight.status()
        self._runs[sortie_id].hub.publish_json(status)
        return status

    def land(self, sortie_id: int, actor: tuple[int, str]) -> dict[str, Any]:
        """Pause the sortie (no new step) and land its vehicle where it is (stored)."""
        flight = self._live_flight(sortie_id)
        run = self._runs[sortie_id]
        with contextlib.suppress(SortieStateError):  # ready, paused or e-stopped already
            run.pause(f"landing: {actor[1]}")
        flight.land()
        self._event(sortie_id, "land", run.loop.t, {"by": actor[1]})
        status = flight.status()
        run.hub.publish_json(status)
        return status

    def _live_flight(self, sortie_id: int) -> MavlinkFlight:
        flight, run = self._flights.get(sortie_id), self._runs.get(sortie_id)
        if flight is None or run is None:
            raise FlightCommandError(
                f"sortie {sortie_id} flies no MAVLink vehicle on this server"
                " (the built-in simulator needs no take-off)"
            )
        if not run.live:
            raise FlightCommandError(f"sortie {sortie_id} has ended")
        return flight

    def _failsafe(self, sortie_id: int | None, event: FailsafeEvent) -> None:
        """A failsafe tripped: stored, shown, and the sortie paused when it must be."""
        record = event.record()
        if sortie_id is None:  # before the sortie exists (take-off): the log must say it
            log.warning("failsafe before the sortie started: %s", record)
            return
        self._event(sortie_id, record["kind"], record["t"], record["detail"])
        run = self._runs.get(sortie_id)
        if run is None:
            return
        message = {"type": "failsafe", "kind": record["kind"], "t": record["t"]}
        run.hub.publish_json({**message, "reason": event.reason, "response": event.response})
        if event.pause:
            with contextlib.suppress(SortieStateError):
                run.pause(f"failsafe: {record['kind']}")
            # The sortie's pause is now the latch: resuming it is the acknowledgement.
            flight = self._flights.get(sortie_id)
            if flight is not None:
                flight.guard.resume()

    def _net(self, checkpoint_id: int) -> RiverNet:
        # Each sortie gets its own copy: a hot-swap replaces one sortie's net object, and
        # numpy snapshots (FastPolicy) must not be shared across threads mid-update.
        if checkpoint_id not in self._nets:
            with self.sessions() as session:  # the store's bytes, sha256-checked
                try:
                    loaded = load_registered(session, get_checkpoint(session, checkpoint_id))
                except CheckpointFileError as exc:
                    raise NoCheckpointError(f"cannot fly it: {exc}") from exc
            self._nets[checkpoint_id] = loaded.net.eval()
        return copy.deepcopy(self._nets[checkpoint_id])

    def _event(self, sortie_id: int, kind: str, t: int | None, detail: dict[str, Any]) -> None:
        try:
            with self.sessions() as session:
                record_failsafe(session, kind=kind, sortie_id=sortie_id, t=t, detail=detail)
                if kind == "estop":
                    record_audit(
                        session,
                        action="sortie.estop",
                        actor_id=detail.get("by_id"),
                        target=f"sortie:{sortie_id}",
                        detail={"t": t},
                    )
        except Exception:  # an event that cannot be stored must not stop the hold itself
            log.exception("sortie %s: failsafe event %s not stored", sortie_id, kind)

    def _end(
        self,
        sortie_id: int,
        reason: EndReason | None,
        final_obs: np.ndarray | None,
        note: str | None,
    ) -> None:
        try:
            self.recorder.end_sortie(sortie_id, end_reason=reason, final_obs=final_obs, notes=note)
        finally:
            flight = self._flights.get(sortie_id)
            if flight is not None:
                flight.close()  # lands the drone, then lets go of the link

    # -------------------------------------------------------------- shutdown
    def stop_live(self, reason: str) -> None:
        """End every live sortie with ``reason`` (each finishes the step in progress)."""
        for run in self.live_runs():
            try:
                run.stop(reason)
            except Exception:
                log.exception("sortie %s did not stop cleanly", run.sortie_id)

    def stop_all(self, reason: str) -> None:
        """``stop_live``, then let go of the encoding and writing pools (shutdown)."""
        self.stop_live(reason)
        self.media.shutdown(wait=True)
        self.store_encoder.shutdown(wait=True)
        self.frame_writer.shutdown(wait=True)
