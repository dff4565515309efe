"""The loop's recorder in the server: each decided step committed to the store, frames too.

Frames are known at proposal time, the decision only later; so the frame files are
encoded and written (durably) in the background while the overseer looks at the
proposal, and ``record`` then only commits the step row that points at them. The time
between a decision and its command is one database commit.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future

import numpy as np

from core.runner import Frame, LoopObserver, LoopStep, Proposal, VehiclePose
from storage.frames import FrameStore
from storage.models import DecisionSource
from storage.recorder import GeoPosition, Pose, SortieRecorder, StepRecord

FrameRefs = tuple[str | None, str | None]  # (rgb sha256, mask sha256)


class StoreSink(LoopObserver):
    """``core.runner.interfaces.StepSink`` writing to a ``SortieRecorder``.

    Add it to the loop's observers too (it prepares each step's frames on
    ``on_proposal``). RGB frames are stored ``frame_width`` wide, the mask whole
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
    ) -> None:
        self.recorder = recorder
        self.frames = frames
        self.sortie_id = sortie_id
        self.frame_width = frame_width
        self.executor = executor
        self.last_step_id: int | None = None
        self._prepared: dict[int, Future[FrameRefs]] = {}

    def on_proposal(self, t: int, frame: Frame, proposal: Proposal) -> None:
        """Start writing step ``t``'s frames while it waits for its decision."""
        previous = self._prepared.get(t)
        if previous is None:  # a held step is offered again: its frames are on their way
            self._prepared[t] = self.executor.submit(self._store_frames, frame, frame.segmentation)

    def _store_frames(self, frame: Frame, mask: np.ndarray | None) -> FrameRefs:
        rgb = self.frames.put_rgb(frame.rgb_at(self.frame_width)) if frame.has_image else None
        stored_mask = None
        if mask is not None:
            stored_mask = self.frames.put_mask((np.asarray(mask) >= 0.5).astype(np.float32))
        return rgb, stored_mask

    def record(self, step: LoopStep) -> None:
        """Commit ``step`` (its frames first); returns once it is durable."""
        prepared = self._prepared.pop(step.t, None)
        rgb_ref, mask_ref = (
            prepared.result() if prepared is not None else self._store_frames(step.frame, step.mask)
        )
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
            rgb_frame=rgb_ref,
            mask_frame=mask_ref,
            checkpoint_id=proposal.checkpoint_id,
            decided_by_id=decision.decided_by,
            decision_source=DecisionSource(decision.origin.value),
            decision_latency_ms=decision.latency_ms,
            done=hitl.done,
            end_reason=hitl.end_reason,
            excluded=hitl.excluded,
        )
        self.last_step_id = self.recorder.record_step(self.sortie_id, record)
