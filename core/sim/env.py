"""``RiverEnv``: the Gymnasium environment of vision-driven river following."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from core.actions import N_BRANCHES, N_CHOICES, NOOP, Action, effective_action
from core.end_reasons import EndReason
from core.perception.patchify import GRID, patchify_mask
from core.sim.camera import Camera, make_camera
from core.sim.config import RiverConfig
from core.sim.corridor import CorridorLimits, corridor_violation, limits_from_degrees, yaw_error
from core.sim.errors import EpisodeStateError, InvalidInitialConditionError, SimConfigError
from core.sim.initial_conditions import (
    InitialCondition,
    pick_initial_condition,
    sample_initial_condition,
)
from core.sim.kinematics import Pose, StepSizes, apply_action
from core.sim.perception_noise import corrupt_mask
from core.sim.renderer import render_rgb, render_water_mask, sky_rows
from core.sim.river import River, RiverLocation
from core.sim.river_generation import make_river
from core.sim.snapshot import SimSnapshot

OBS_BITS = GRID * GRID


class RiverEnv(gym.Env[np.ndarray, np.ndarray]):
    """A drone flying body-frame waypoint steps over a procedural river.

    Construct with a ``RiverConfig`` and/or keyword overrides of its fields
    (``RiverEnv(preset="hard", river_seed=3)``); pass ``river=`` to share a generated
    river between environments.

    Observation: the 16x16 water patch grid of the first-person mask, flattened row-major
    (MultiBinary(256), int8). Reward: 1 for entering a segment not visited before in the
    episode (the spawn segment counts as visited), else 0; so the episodic reward is
    ``info["segments_covered"]``.

    Endings: Collision (inside a deck or pier), OutOfVolumeVertical (outside the altitude
    band), OutOfVolumeHorizontal (beyond ``corridor_width_scale`` x the local half width,
    or before the source), YawOverDeviation (heading error to the local tangent above
    ``yaw_limit_deg``), Success (entering the last segment), Idle (``idle_limit`` steps
    without a new segment) -- all ``terminated`` -- and MaxStepReached (``max_steps``),
    reported as ``truncated``. A safety ending's step earns no reward.

    ``info``: end_reason (EndReason | None), pose (x, y, z, yaw_rad), segment,
    segments_covered, n_segments, coverage (segments_covered / n_segments),
    effective_action (after the switches), step, ic, and s_m / lateral_m /
    yaw_error_rad (position relative to the river).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        config: RiverConfig | None = None,
        *,
        render_mode: str | None = None,
        river: River | None = None,
        **overrides: Any,
    ) -> None:
        unknown = sorted(set(overrides) - RiverConfig.field_names())
        if unknown:
            raise SimConfigError(f"unknown RiverEnv setting(s): {', '.join(unknown)}")
        base = config if config is not None else RiverConfig()
        if not isinstance(base, RiverConfig):
            raise SimConfigError(f"config must be a RiverConfig, got {type(base).__name__}")
        self.config = replace(base, **overrides) if overrides else base
        if render_mode not in (None, "rgb_array"):
            raise SimConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        if river is None:
            river = make_river(
                cfg.preset,
                cfg.river_seed,
                segment_length_m=cfg.segment_length_m,
                cell_m=cfg.raster_cell_m,
            )
        elif (river.preset.name, river.seed, river.segment_length_m) != self._river_key():
            raise SimConfigError("the river passed in was not built from this config's preset/seed")
        self.river = river
        self.action_space = spaces.MultiDiscrete(np.full(N_BRANCHES, N_CHOICES, dtype=np.int64))
        self.observation_space = spaces.MultiBinary(OBS_BITS)
        self._limits: CorridorLimits = limits_from_degrees(
            cfg.altitude_band_m, cfg.yaw_limit_deg, cfg.corridor_width_scale
        )
        self._sizes = StepSizes(
            cfg.vertical_step_m, cfg.yaw_step_deg, cfg.longitudinal_step_m, cfg.lateral_step_m
        )
        # The mask sees exactly the display's field of view, squeezed to 128x128.
        disp_w, disp_h = cfg.display_size
        self._mask_camera = make_camera(
            cfg.mask_size, cfg.mask_size, cfg.fov_deg, cfg.pitch_deg, aspect=disp_w / disp_h
        )
        self._display_cameras: dict[tuple[int, int], tuple[Camera, np.ndarray]] = {}
        self._noise_rng = np.random.default_rng(0)
        self._pose: Pose | None = None
        self._where: RiverLocation | None = None
        self._ic: InitialCondition | None = None
        self._step = 0
        self._idle = 0
        self._covered = 0
        self._segment = 0
        self._visited = np.zeros(river.n_segments, dtype=bool)
        self._end_reason: EndReason | None = None
        self._done = False
        self._last_eff: Action = NOOP
        # Masks are kept as 0/1 uint8 (cheap to render and patchify); the public
        # accessors hand out float32 copies.
        self._mask = np.zeros((cfg.mask_size, cfg.mask_size), dtype=np.uint8)
        self._observed = self._mask
        self._deck = np.zeros(self._mask.shape, dtype=bool)
        self._obs = np.zeros(OBS_BITS, dtype=np.int8)
        self._stale = False  # the renders lag the pose (after ``advance``)

    # ----------------------------------------------------------------- episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode from a random IC (reproducible from ``seed``) or a given one.

        ``options``: ``{"ic": InitialCondition}`` or ``{"ic_index": i}`` into the config's
        ``initial_conditions``. A random IC always starts inside the corridor (a draw
        outside it is redrawn from the same stream); a given one that does not raises
        ``InvalidInitialConditionError`` naming the ending it would trigger.
        """
        if seed is not None:
            from core.sim.errors import check_seed

            seed = check_seed("reset seed", seed)
        super().reset(seed=seed)
        ic = pick_initial_condition(
            options or {},
            self.config.initial_conditions,
            # A draw can land just outside the corridor (near the source, the centre
            # line's nearest point on a bend lies before it): it is redrawn from the
            # seed's stream.
            draw=lambda: sample_initial_condition(
                self.river,
                self.np_random,
                altitude_m=self.config.spawn_altitude_m,
                max_yaw_offset_deg=self.config.spawn_yaw_deg,
                valid=lambda ic: corridor_violation(self.river, ic.pose, self._limits)[0] is None,
            ),
        )
        pose = ic.pose
        reason, where = corridor_violation(self.river, pose, self._limits)
        if reason is not None:
            raise InvalidInitialConditionError(
                f"initial condition {ic} is not a valid start: it would end as {reason}"
            )
        # Drawn on every reset, noise or not, so the spawn stream does not depend on it.
        self._noise_rng = np.random.default_rng(int(self.np_random.integers(0, 2**63 - 1)))
        self._ic = ic
        self._pose = pose
        self._step = 0
        self._idle = 0
        self._covered = 0
        self._visited = np.zeros(self.river.n_segments, dtype=bool)
        self._where = where
        self._segment = self.river.segment_of(where.s_m)
        self._visited[self._segment] = True  # where it starts is not "entered"
        self._end_reason = None
        self._done = False
        self._last_eff = NOOP
        self._render_observation()
        return self._obs.copy(), self._info()

    def step(
        self, action: Sequence[int] | np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Execute one action; see the class docstring for reward and endings."""
        reward, terminated, truncated = self._advance(action)
        self._render_observation()
        return self._obs.copy(), reward, terminated, truncated, self._info()

    def advance(
        self, action: Sequence[int] | np.ndarray
    ) -> tuple[float, bool, bool, dict[str, Any]]:
        """``step`` without the observation: reward, terminated, truncated, info.

        The camera is rendered only when the observation is next asked for (the masks,
        ``current_observation``), so a runner that must know an action's outcome before
        sending it (``SimVehicle.preview``) does not wait for the render.
        """
        reward, terminated, truncated = self._advance(action)
        self._stale = True
        return reward, terminated, truncated, self._info()

    def _advance(self, action: Sequence[int] | np.ndarray) -> tuple[float, bool, bool]:
        if self._pose is None:
            raise EpisodeStateError("call reset() before step()")
        if self._done:
            raise EpisodeStateError(
                f"the episode already ended ({self._end_reason}); call reset() or restore()"
            )
        eff = effective_action(action, self.config.switches)
        self._last_eff = eff
        self._pose = apply_action(self._pose, eff, self._sizes)
        self._step += 1
        reason, where = corridor_violation(self.river, self._pose, self._limits)
        self._where = where
        self._segment = self.river.segment_of(where.s_m)
        reward = 0.0
        if reason is None:
            if not self._visited[self._segment]:
                self._visited[self._segment] = True
                self._covered += 1
                self._idle = 0
                reward = 1.0
            else:
                self._idle += 1
            if self._segment == self.river.n_segments - 1:
                reason = EndReason.SUCCESS
            elif self._idle >= self.config.idle_limit:
                reason = EndReason.IDLE
        terminated = reason is not None
        truncated = False
        if not terminated and self._step >= self.config.max_steps:
            reason = EndReason.MAX_STEP_REACHED
            truncated = True
        self._end_reason = reason
        self._done = terminated or truncated
        return reward, terminated, truncated

    # -------------------------------------------------------------- rendering
    def render(self) -> np.ndarray:
        """The display RGB frame (``render_mode`` 'rgb_array')."""
        return self.render_rgb(self.config.display_size)

    def render_rgb(
        self, size: tuple[int, int] | None = None, pose: Pose | None = None
    ) -> np.ndarray:
        """First-person RGB frame (H, W, 3) uint8 at ``size`` = (width, height).

        The field of view is the display's at any size (``fov_deg`` across, the display's
        aspect); sizes of another aspect are that view stretched. ``pose`` renders the
        view from another pose on this river (a frame rendered after the env moved on).
        """
        pose = pose if pose is not None else self._require_pose()
        w, h = size if size is not None else self.config.display_size
        key = (int(w), int(h))
        if key not in self._display_cameras:
            # Every size shows the same view (the display's), so a 128x128 frame lines up
            # pixel for pixel with the mask.
            disp_w, disp_h = self.config.display_size
            cam = make_camera(
                key[0], key[1], self.config.fov_deg, self.config.pitch_deg, aspect=disp_w / disp_h
            )
            self._display_cameras[key] = (cam, sky_rows(cam))
        cam, sky = self._display_cameras[key]
        return render_rgb(cam, self.river, pose, sky)

    def render_mask(self) -> np.ndarray:
        """Ground-truth (128, 128) float32 water mask of the current view."""
        self._require_pose()
        self._fresh()
        return self._mask.astype(np.float32)

    def observed_mask(self) -> np.ndarray:
        """The mask the policy sees (the truth, or its corrupted version with noise on)."""
        self._require_pose()
        self._fresh()
        return self._observed.astype(np.float32)

    def deck_mask(self) -> np.ndarray:
        """(128, 128) bool pixels of the current view covered by a bridge deck."""
        self._require_pose()
        self._fresh()
        return self._deck.copy()

    # -------------------------------------------------------- snapshot/restore
    def snapshot(self) -> SimSnapshot:
        """A full copy of the episode state (visited set, counters, RNGs, renders)."""
        pose = self._require_pose()
        assert self._ic is not None
        return SimSnapshot(
            river_key=self._river_key(),
            pose=pose,
            step=self._step,
            idle_steps=self._idle,
            segments_covered=self._covered,
            segment=self._segment,
            visited=self._visited.copy(),
            end_reason=self._end_reason,
            done=self._done,
            ic=self._ic,
            np_random_state=self.np_random.bit_generator.state,
            noise_state=self._noise_rng.bit_generator.state,
            mask=self._mask,
            observed=self._observed,
            deck=self._deck,
            obs=self._obs,
            last_effective_action=self._last_eff,
            where=self._where,
            stale=self._stale,
        )

    def restore(self, snapshot: SimSnapshot) -> None:
        """Put the episode back exactly where ``snapshot`` was taken."""
        if not isinstance(snapshot, SimSnapshot):
            raise EpisodeStateError(f"restore() needs a SimSnapshot, got {type(snapshot).__name__}")
        if snapshot.river_key != self._river_key():
            raise EpisodeStateError(
                f"snapshot of river {snapshot.river_key} cannot restore river {self._river_key()}"
            )
        self._pose = snapshot.pose
        self._step = snapshot.step
        self._idle = snapshot.idle_steps
        self._covered = snapshot.segments_covered
        self._segment = snapshot.segment
        self._visited = snapshot.visited.copy()
        self._end_reason = snapshot.end_reason
        self._done = snapshot.done
        self._ic = snapshot.ic
        self.np_random.bit_generator.state = snapshot.np_random_state
        self._noise_rng.bit_generator.state = snapshot.noise_state
        # Renders are replaced, never written in place, so sharing them is safe.
        self._mask = snapshot.mask
        self._observed = snapshot.observed
        self._deck = snapshot.deck
        self._obs = snapshot.obs
        self._last_eff = snapshot.last_effective_action
        self._where = snapshot.where
        self._stale = snapshot.stale

    # ------------------------------------------------------------- accessors
    @property
    def pose(self) -> Pose:
        """Current pose (x, y, z, yaw)."""
        return self._require_pose()

    def current_observation(self) -> np.ndarray:
        """The observation of the current state (as returned by the last reset/step)."""
        self._require_pose()
        self._fresh()
        return self._obs.copy()

    def current_info(self) -> dict[str, Any]:
        """The info dict of the current state."""
        self._require_pose()
        return self._info()

    # --------------------------------------------------------------- helpers
    def _river_key(self) -> tuple[str, int, float]:
        return (self.config.preset, self.config.river_seed, float(self.config.segment_length_m))

    def _require_pose(self) -> Pose:
        if self._pose is None:
            raise EpisodeStateError("call reset() first")
        return self._pose

    def _fresh(self) -> None:
        if self._stale:  # moved by ``advance``: render what the camera sees now
            self._render_observation()

    def _render_observation(self) -> None:
        assert self._pose is not None
        self._stale = False
        self._mask, self._deck = render_water_mask(self._mask_camera, self.river, self._pose)
        severity = self.config.perception_noise
        if severity > 0.0:
            noisy = corrupt_mask(self._mask, self._deck, self._noise_rng, severity)
            self._observed = (noisy >= 0.5).astype(np.uint8)
        else:
            self._observed = self._mask
        # A 0/1 uint8 array viewed as bool is exactly the water test of the patch rule.
        self._obs = patchify_mask(self._observed.view(bool)).reshape(-1).astype(np.int8)

    def _info(self) -> dict[str, Any]:
        assert self._pose is not None and self._where is not None
        n = self.river.n_segments
        where = self._where
        return {
            "end_reason": self._end_reason,
            "pose": tuple(self._pose),
            "segment": self._segment,
            "segments_covered": self._covered,
            "n_segments": n,
            "coverage": self._covered / n,
            "effective_action": self._last_eff,
            "step": self._step,
            "ic": self._ic,
            "s_m": where.s_m,
            "lateral_m": where.lateral_m,
            "yaw_error_rad": yaw_error(self._pose, where),
        }
