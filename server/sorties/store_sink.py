"""The loop's recorder in the server: each decided step committed to the store, frames too.

What must be durable before the vehicle moves is the decision record (observation,
proposal, decision, who, when). Its frames are evidence for annotators; the RGB frame is
known as soon as the loop reads it (right after the previous command), so it is encoded
in the background from then on, through the proposal and while the overseer looks at
it; the mask, small, is encoded with the proposal. Their addresses (the sha256 of the
PNG bytes) go into the step row.
The files themselves are written, fsynced and renamed into place right behind the
commit, off the path between decision and command. The cost of that choice: a power
cut in the few milliseconds after a commit can leave a step whose frame file is
missing (the API then answers 404 for that frame); the step and everything the
learning needs stay. ``flush`` waits for every pending file (at a sortie's end).
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Executor, Future

import numpy as np

from core.queries import QueryResult
from core.runner import Frame, LoopObserver, LoopStep, Proposal, VehiclePose
from storage.frames import FrameStore, encode_mask_png, encode_rgb_png, frame_address
from storage.models import DecisionSource
from storage.recorder import GeoPosition, Pose, QueryRecord, SortieRecorder, StepRecord

log = logging.getLogger(__name__)


Png = tuple[bytes, str]  # PNG bytes and their address (sha256), computed off the loop


def _png(data: bytes) -> Png:
    return data, frame_address(data)


def _mask_png(mask: np.ndarray) -> Png:
    """The stored mask: water (>= 0.5) as 255, as the policy's patch rule reads it."""
    return _png(encode_mask_png(((np.asarray(mask) >= 0.5) * 255).astype(np.uint8)))


def _query_record(query: QueryResult | None) -> QueryRecord | None:
    """The stored form of an asked step's query (in the step's own row: as durable)."""
    if query is None:
        return None
    return QueryRecord(
        rule=query.ask.rule,
        score=query.ask.score,
        probability=query.ask.probability,
        answer=str(query.answer),
        latency_ms=query.latency_ms,
    )


class StoreSink(LoopObserver):
    """``core.runner.interfaces.StepSink`` writing to a ``SortieRecorder``.

    Add it to the loop's observers too (it encodes each step's frames from
    ``on_frame`` and ``on_proposal`` on). RGB frames are stored ``frame_width`` wide, the mask whole
    (128x128), as the policy saw it.
    """

    def __init__(
        self,
        recorder: SortieRecorder,
        frames: FrameStore,
        sortie_id: int,
        *,
        frame_width: int,
        executor: Executor,
        writer: Executor | None = None,
    ) -> None:
        self.recorder = recorder
        self.frames = frames
        self.sortie_id = sortie_id
        self.frame_width = frame_width
        self.executor = executor
        # Files go through their own pool: a thread blocked in fsync must never delay
        # the encoding that a decision waits for.
        self.writer = writer or executor
        self.last_step_id: int | None = None
        self.failed_writes = 0
        self._rgb: dict[int, Future[Png]] = {}  # by step index, encoding ahead
        self._masks: dict[int, Png | None] = {}
        self._writes: set[Future[list[str]]] = set()
        self._lock = threading.Lock()

    def on_frame(self, t: int, frame: Frame) -> None:
        """Start encoding step ``t``'s RGB frame as soon as the loop has read it."""
        if frame.has_image and t not in self._rgb:
            self._rgb[t] = self.executor.submit(self._encode_rgb, frame)

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        """Step ``t`` waits for its decision: its mask is known now (a held step offered
        again is already encoded)."""
        self.on_frame(t, frame)  # a loop driven without on_frame: start it here
        if t not in self._masks:
            mask = frame.segmentation
            self._masks[t] = _mask_png(mask) if mask is not None else None

    def _encode_rgb(self, frame: Frame) -> Png:
        return _png(encode_rgb_png(frame.rgb_at(self.frame_width)))

    def _encoded(self, step: LoopStep) -> tuple[Png | None, Png | None]:
        """Step ``step.t``'s RGB and mask PNGs: those encoded ahead, or encoded now."""
        pending = self._rgb.pop(step.t, None)
        if pending is not None:
            rgb: Png | None = pending.result()
        else:
            rgb = self._encode_rgb(step.frame) if step.frame.has_image else None
        mask = self._masks.pop(step.t) if step.t in self._masks else _mask_png(step.mask)
        return rgb, mask

    def record(self, step: LoopStep) -> None:
        """Commit ``step``; returns once it is durable (its frame files follow at once)."""
        rgb, mask = self._encoded(step)
        pose = step.frame.pose
        telemetry = step.frame.telemetry  # a MAVLink vehicle's (core.vehicle.telemetry)
        if pose is None and isinstance(telemetry.get("pose"), dict):
            p = telemetry["pose"]
            pose = VehiclePose(p["x"], p["y"], p["z"], p["yaw"])
        geo = None
        if telemetry.get("lat_deg") is not None and telemetry.get("lon_deg") is not None:
            alt = telemetry.get("abs_alt_m")
            geo = GeoPosition(
                telemetry["lat_deg"], telemetry["lon_deg"], alt if alt is not None else 0.0
            )
        hitl, decision, proposal = step.hitl, step.decision, step.proposal
        record = StepRecord(
            t=step.t,
            obs=step.obs,
            agent_action=proposal.action,
            executed_action=step.executed,
            intervened=decision.intervened,
            human_action=decision.human_action,
            branch_probs=proposal.probs,
            agent_logp=proposal.logp,
            label=decision.label,
            true_reward=hitl.true_reward,
            estimated_reward=proposal.reward_estimate,
            pose=Pose(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad) if pose else None,
            geo=geo,
            rgb_frame=rgb[1] if rgb is not None else None,
            mask_frame=mask[1] if mask is not None else None,
            checkpoint_id=proposal.checkpoint_id,
            decided_by_id=decision.decided_by,
            decision_source=DecisionSource(decision.origin.value),
            decision_latency_ms=decision.latency_ms,
            done=hitl.done,
            end_reason=hitl.end_reason,
            excluded=hitl.excluded,
            query=_query_record(decision.query),
        )
        self.last_step_id = self.recorder.record_step(self.sortie_id, record)
        pngs = [png[0] for png in (rgb, mask) if png is not None]
        if pngs:
            self._write_later(pngs)

    def _write_later(self, pngs: list[bytes]) -> None:
        future = self.writer.submit(self.frames.put_pngs, pngs)  # one job: fewer syncs
        with self._lock:
            self._writes.add(future)
        future.add_done_callback(self._written)

    def _written(self, future: Future[list[str]]) -> None:
        with self._lock:
            self._writes.discard(future)
        if future.exception() is not None:
            self.failed_writes += 1
            log.error(
                "sortie %s: a frame file was not written: %s", self.sortie_id, future.exception()
            )

    def flush(self, timeout_s: float = 30.0) -> None:
        """Wait until every frame file of a recorded step is on disk."""
        with self._lock:
            pending = list(self._writes)
        for future in pending:
            future.exception(timeout=timeout_s)

    def on_end(self, reason: str | None) -> None:
        """The sortie ended: its frame files are all written before it is reported closed.

        A write still not done after ``flush``'s wait is logged, not raised: the loop tells
        its observers of the end from its last step, and a slow disk must not turn the
        episode's end into an error (the sortie still closes with its end reason)."""
        try:
            self.flush()
        except TimeoutError:
            log.exception("sortie %s: frame files still unwritten at the end", self.sortie_id)
