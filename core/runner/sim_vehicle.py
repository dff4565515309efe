"""The simulator as frame source and vehicle: one ``RiverEnv`` behind the loop's interfaces."""

from __future__ import annotations

from typing import Any

from core.actions import Action
from core.end_reasons import EndReason
from core.runner.types import Execution, Frame, VehiclePose
from core.sim import InitialCondition, RiverEnv, reset_env
from core.sim.kinematics import Pose


def _vehicle_pose(pose: Pose) -> VehiclePose:
    return VehiclePose(float(pose.x), float(pose.y), float(pose.z), float(pose.yaw))


class SimVehicle:
    """A ``RiverEnv`` flown by the loop: frames from its camera, actions by its kinematics.

    ``hold`` changes nothing: a simulated drone does not drift, and simulated time only
    moves with an executed step. ``preview`` steps a copy of the state and keeps the
    result, so recording before the command costs no second simulation step; neither
    renders the camera (the next ``read`` does).
    """

    def __init__(self, env: RiverEnv, *, display_size: tuple[int, int] | None = None) -> None:
        self.env = env
        self.display_size = display_size or env.config.display_size
        self._info: dict[str, Any] = {}
        # (the action as a plain tuple, its execution, the state after it)
        self._preview: tuple[tuple[int, ...], Execution, Any] | None = None
        self.holds = 0

    def start(
        self,
        *,
        ic_seed: int | None = None,
        ic: InitialCondition | None = None,
        reset_seed: int | None = None,
    ) -> Frame:
        """Reset to a seeded random IC or to a given one; the first frame."""
        _, self._info = reset_env(self.env, ic_seed, ic, reset_seed=reset_seed)
        self._preview = None
        return self.read()

    @property
    def info(self) -> dict[str, Any]:
        """The env's info dict of the current state."""
        return self._info

    def read(self) -> Frame:
        """The current view; the RGB image is rendered only if someone asks for it."""
        env, pose = self.env, self.env.pose
        size = self.display_size
        return Frame(
            t=int(self._info.get("step", 0)),
            truth_mask=env.observed_mask(),
            render=lambda: env.render_rgb(size, pose=pose),
            render_at=lambda w: env.render_rgb((w, round(w * size[1] / size[0])), pose=pose),
            pose=_vehicle_pose(pose),
            telemetry={
                "segment": self._info.get("segment"),
                "coverage": self._info.get("coverage"),
            },
        )

    def preview(self, action: Action) -> Execution:
        """What ``execute(action)`` will return (the state is put back until then).

        The same action previewed again before anything executes is answered from the
        first preview (the loop previews the proposal before the decision comes).
        """
        if self._preview is not None and self._preview[0] == tuple(action):
            return self._preview[1]
        before = self.env.snapshot()
        execution = self._step(action)
        after = (self.env.snapshot(), self._info)
        self.env.restore(before)
        self._info = self.env.current_info()
        self._preview = (tuple(action), execution, after)
        return execution

    def execute(self, action: Action) -> Execution:
        """Step the simulator (reusing the preview of the same action)."""
        if self._preview is not None and self._preview[0] == tuple(action):
            _, execution, (snapshot, info) = self._preview
            self._preview = None
            self.env.restore(snapshot)
            self._info = info
            return execution
        self._preview = None
        return self._step(action)

    def hold(self, reason: str) -> None:
        """Nothing moves in a simulator between steps; counted for the record."""
        self.holds += 1

    def _step(self, action: Action) -> Execution:
        # The camera renders when the next frame is read, after the command: the outcome
        # does not depend on it.
        reward, terminated, truncated, info = self.env.advance(action)
        self._info = info
        reason = info["end_reason"]
        return Execution(
            reward=float(reward),
            terminated=bool(terminated),
            truncated=bool(truncated),
            end_reason=EndReason(reason) if reason is not None else None,
            pose=_vehicle_pose(self.env.pose),
            info=info,
        )
