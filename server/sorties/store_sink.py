"""The loop's recorder in the server: each decided step committed to the store, frames too."""

from __future__ import annotations

import cv2
import numpy as np

from core.runner import LoopStep
from storage.frames import FrameStore
from storage.models import DecisionSource
from storage.recorder import Pose, SortieRecorder, StepRecord


class StoreSink:
    """``core.runner.interfaces.StepSink`` writing to a ``SortieRecorder``.

    RGB frames are stored downscaled (``frame_width`` wide) to keep the frame store and
    the per-step cost small; the mask is stored whole (128x128), as the policy saw it.
    """

    def __init__(
        self, recorder: SortieRecorder, frames: FrameStore, sortie_id: int, *, frame_width: int
    ) -> None:
        self.recorder = recorder
        self.frames = frames
        self.sortie_id = sortie_id
        self.frame_width = frame_width
        self.last_step_id: int | None = None

    def record(self, step: LoopStep) -> None:
        """Commit ``step``; returns once it is durable."""
        rgb = None
        if step.frame.has_image:
            image = step.frame.rgb()
            h, w = image.shape[:2]
            size = (self.frame_width, max(1, round(h * self.frame_width / w)))
            rgb = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        mask = (np.asarray(step.mask) >= 0.5).astype(np.float32)  # stored as 0/255
        pose = step.frame.pose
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
            checkpoint_id=proposal.checkpoint_id,
            decided_by_id=decision.decided_by,
            decision_source=DecisionSource(decision.origin.value),
            decision_latency_ms=decision.latency_ms,
            done=hitl.done,
            end_reason=hitl.end_reason,
            excluded=hitl.excluded,
        )
        self.last_step_id = self.recorder.record_step(self.sortie_id, record, rgb=rgb, mask=mask)
