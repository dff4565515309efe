"""Short-horizon rollouts of action sequences from the current state, for the overseer.

Two interchangeable models answer "what happens if the drone flies this sequence?":

- ``KinematicLookahead`` replays the simulator's own step rules (the same
  ``effective_action``, ``apply_action`` and ``corridor_violation`` functions, the same
  visited-segment and idle bookkeeping) on a snapshot's state without rendering the
  camera, about 30 times faster than ``RiverEnv.step``; the overseer's search runs on it.
- ``EnvLookahead`` steps the real environment from a snapshot and restores it after
  every sequence; slower, exact by construction, and the reference the kinematic model
  is tested against.

Neither leaves a trace on the environment: ``KinematicLookahead`` never touches it and
``EnvLookahead`` restores the snapshot it started from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from core.actions import Action, effective_action
from core.end_reasons import EndReason
from core.sim import RiverEnv, SimSnapshot
from core.sim.corridor import CorridorLimits, corridor_violation, limits_from_degrees, yaw_error
from core.sim.kinematics import Pose, StepSizes, apply_action
from core.sim.river import RiverLocation

# Altitude margin saturates this far inside the altitude band: closer than that to the
# floor or the ceiling counts as tight, farther is as good as the middle (the middle of
# the band is not safer, it is where the bridge decks are).
_ALTITUDE_COMFORT_M = 3.0


@dataclass(frozen=True)
class Outcome:
    """What one simulated sequence did: coverage gained, how it ended, how tight it got."""

    gained: int  # new segments entered
    end_reason: EndReason | None  # the ending it ran into (None: still flying)
    steps: int  # steps simulated (fewer than the sequence when it ended early)
    progress_m: float  # arc length advanced downstream
    margin: float  # safety margin in [0, 1] of the last pose (0 when it ended unsafely)

    @property
    def unsafe(self) -> bool:
        """The sequence ran into a safety ending (corridor, yaw, collision)."""
        return self.end_reason is not None and self.end_reason.is_safety_violation


class Lookahead(Protocol):
    """Simulates action sequences from one fixed state."""

    def simulate(self, actions: Sequence[Action]) -> Outcome:
        """Fly ``actions`` from the fixed state and report the outcome."""
        ...


def safety_margin(pose: Pose, where: RiverLocation, limits: CorridorLimits) -> float:
    """How far inside the corridor a pose is, in [0, 1]: mean of lateral, heading and
    altitude margins, each 1 when comfortable and 0 on the limit."""
    lateral_limit = limits.width_scale * where.half_width_m
    m_lat = 1.0 - abs(where.lateral_m) / lateral_limit if lateral_limit > 0 else 0.0
    m_yaw = 1.0 - abs(yaw_error(pose, where)) / limits.yaw_limit_rad
    lo, hi = limits.altitude_band_m
    m_alt = min(pose.z - lo, hi - pose.z) / _ALTITUDE_COMFORT_M
    return (_clip01(m_lat) + _clip01(m_yaw) + _clip01(m_alt)) / 3.0


def _clip01(v: float) -> float:
    return 0.0 if v < 0.0 else 1.0 if v > 1.0 else v


class KinematicLookahead:
    """The simulator's step rules replayed on a snapshot's state, without rendering."""

    def __init__(self, env: RiverEnv, snapshot: SimSnapshot) -> None:
        cfg = env.config
        self._river = env.river
        self._switches = cfg.switches
        self._limits = limits_from_degrees(
            cfg.altitude_band_m, cfg.yaw_limit_deg, cfg.corridor_width_scale
        )
        self._sizes = StepSizes(
            cfg.vertical_step_m, cfg.yaw_step_deg, cfg.longitudinal_step_m, cfg.lateral_step_m
        )
        self._idle_limit = cfg.idle_limit
        self._max_steps = cfg.max_steps
        self._snap = snapshot
        self._s0 = self._river.locate(snapshot.pose.x, snapshot.pose.y).s_m
        # effective_action validates its input through numpy, which costs more than the
        # kinematics; a search asks for the same few actions hundreds of times.
        self._effective: dict[tuple[int, ...], Action] = {}

    @property
    def limits(self) -> CorridorLimits:
        """The corridor limits in force."""
        return self._limits

    def _eff(self, action: Sequence[int]) -> Action:
        key = tuple(action)  # a list or an array from a caller becomes a hashable key
        eff = self._effective.get(key)
        if eff is None:
            eff = self._effective[key] = effective_action(key, self._switches)
        return eff

    def simulate(self, actions: Sequence[Action]) -> Outcome:
        """Replay ``actions`` with the same rules as ``RiverEnv.step``."""
        snap = self._snap
        if snap.done:
            return Outcome(0, snap.end_reason, 0, 0.0, 0.0)
        river = self._river
        pose = snap.pose
        step, idle = snap.step, snap.idle_steps
        newly: set[int] = set()
        where = river.locate(pose.x, pose.y)
        reason: EndReason | None = None
        n = 0
        for action in actions:
            pose = apply_action(pose, self._eff(action), self._sizes)
            step += 1
            n += 1
            reason, where = corridor_violation(river, pose, self._limits)
            seg = river.segment_of(where.s_m)
            if reason is None:
                if not snap.visited[seg] and seg not in newly:
                    newly.add(seg)
                    idle = 0
                else:
                    idle += 1
                if seg == river.n_segments - 1:
                    reason = EndReason.SUCCESS
                elif idle >= self._idle_limit:
                    reason = EndReason.IDLE
            if reason is None and step >= self._max_steps:
                reason = EndReason.MAX_STEP_REACHED
            if reason is not None:
                break
        unsafe = reason is not None and reason.is_safety_violation
        margin = 0.0 if unsafe else safety_margin(pose, where, self._limits)
        return Outcome(len(newly), reason, n, where.s_m - self._s0, margin)


class EnvLookahead:
    """Steps the real environment from a snapshot, restoring it after each sequence."""

    def __init__(self, env: RiverEnv, snapshot: SimSnapshot) -> None:
        cfg = env.config
        self._env = env
        self._snap = snapshot
        self._limits = limits_from_degrees(
            cfg.altitude_band_m, cfg.yaw_limit_deg, cfg.corridor_width_scale
        )
        self._s0 = env.river.locate(snapshot.pose.x, snapshot.pose.y).s_m

    @property
    def limits(self) -> CorridorLimits:
        """The corridor limits in force."""
        return self._limits

    def simulate(self, actions: Sequence[Action]) -> Outcome:
        """Step ``actions`` on the environment, then put it back as it was."""
        env, snap = self._env, self._snap
        if snap.done:
            return Outcome(0, snap.end_reason, 0, 0.0, 0.0)
        env.restore(snap)
        gained, n = 0, 0
        reason: EndReason | None = None
        try:
            for action in actions:
                _, reward, terminated, truncated, info = env.step(action)
                n += 1
                gained += int(float(reward) > 0)
                if terminated or truncated:
                    reason = info["end_reason"]
                    break
            pose = env.pose
            where = env.river.locate(pose.x, pose.y)
        finally:
            env.restore(snap)
        unsafe = reason is not None and reason.is_safety_violation
        margin = 0.0 if unsafe else safety_margin(pose, where, self._limits)
        return Outcome(gained, reason, n, where.s_m - self._s0, margin)
