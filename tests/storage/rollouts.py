"""Seeded sortie generators for the storage tests: the real simulator, or synthetic steps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.actions import Action
from core.buffer import HitlStep
from core.end_reasons import EndReason
from storage.recorder import Pose, SortieRecorder, StepRecord


@dataclass
class Rollout:
    """One episode as the runner saw it: what to record, and the in-memory buffer steps."""

    records: list[StepRecord] = field(default_factory=list)
    steps: list[HitlStep] = field(default_factory=list)
    rgbs: list[np.ndarray] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    final_obs: np.ndarray | None = None
    end_reason: EndReason | None = None


def _overseer(t: int, agent: Action) -> Action | None:
    """A tiny deterministic overseer: every 4th step it overrides with 'forward'."""
    if t % 4 == 1:
        return (1, 1, 0, 1) if agent != (1, 1, 0, 1) else (1, 0, 1, 1)
    if t % 7 == 3:
        return agent  # pressed a key that equals the proposal: intervened, no preference
    return None


def _record(t: int, obs: np.ndarray, agent: Action, rng: np.random.Generator) -> StepRecord:
    human = _overseer(t, agent)
    probs = rng.dirichlet(np.ones(3), size=4)
    logp = float(np.sum(np.log(probs[np.arange(4), list(agent)])))
    return StepRecord(
        t=t,
        obs=obs,
        agent_action=agent,
        human_action=human,
        executed_action=human if human is not None else agent,
        intervened=human is not None,
        branch_probs=probs.reshape(-1),
        agent_logp=logp,
        label=1.0 if t % 5 == 0 else 0.0,
        estimated_reward=float(rng.normal()),
    )


def _to_hitl(rec: StepRecord, reward: float, done: bool, reason: EndReason | None) -> HitlStep:
    return HitlStep(
        obs=rec.obs,
        agent_action=tuple(rec.agent_action),  # type: ignore[arg-type]
        human_action=tuple(rec.human_action) if rec.human_action is not None else None,  # type: ignore[arg-type]
        executed_action=tuple(rec.executed_action),  # type: ignore[arg-type]
        intervened=rec.intervened,
        label=rec.label,
        agent_logp=rec.agent_logp,
        true_reward=reward,
        done=done,
        end_reason=reason,
    )


def sim_rollout(
    *, ic_seed: int, river_seed: int = 0, max_steps: int = 60, with_frames: bool = True
) -> Rollout:
    """A RiverEnv episode with a seeded random policy and the deterministic overseer."""
    from core.sim import RiverConfig, RiverEnv

    env = RiverEnv(RiverConfig(preset="medium", river_seed=river_seed))
    rng = np.random.default_rng(ic_seed)
    obs, info = env.reset(seed=ic_seed)
    out = Rollout()
    for t in range(max_steps):
        agent: Action = tuple(int(v) for v in rng.integers(0, 3, 4))  # type: ignore[assignment]
        if rng.random() < 0.5:
            agent = (1, 1, 0, 1)  # mostly fly forward so the episode lasts a while
        rec = _record(t, np.asarray(obs, dtype=np.uint8), agent, rng)
        x, y, z, yaw = info["pose"]
        if with_frames:
            out.rgbs.append(env.render_rgb(size=(80, 60)))
            out.masks.append(env.render_mask())
        next_obs, reward, term, trunc, info = env.step(np.asarray(rec.executed_action))
        last = term or trunc or t == max_steps - 1
        reason = info["end_reason"] if (term or trunc) else None
        rec = StepRecord(
            **{
                **rec.__dict__,
                "pose": Pose(x, y, z, yaw),
                "true_reward": float(reward),
                "done": bool(term or trunc),
                "end_reason": reason,
            },
        )
        out.records.append(rec)
        out.steps.append(_to_hitl(rec, float(reward), bool(term or trunc), reason))
        obs = next_obs
        if last:
            out.end_reason = reason
            break
    out.final_obs = np.asarray(obs, dtype=np.uint8)
    return out


def synthetic_rollout(*, seed: int, n_steps: int = 20) -> Rollout:
    """Random grids and actions, same overseer: for tests that do not need the simulator."""
    rng = np.random.default_rng(seed)
    out = Rollout()
    for t in range(n_steps):
        agent: Action = tuple(int(v) for v in rng.integers(0, 3, 4))  # type: ignore[assignment]
        obs = rng.integers(0, 2, 256).astype(np.uint8)
        rec = _record(t, obs, agent, rng)
        done = t == n_steps - 1
        reason = EndReason.MAX_STEP_REACHED if done else None
        rec = StepRecord(
            **{
                **rec.__dict__,
                "true_reward": float(t % 3 == 0),
                "done": done,
                "end_reason": reason,
            },
        )
        out.records.append(rec)
        out.steps.append(_to_hitl(rec, float(t % 3 == 0), done, reason))
    out.final_obs = rng.integers(0, 2, 256).astype(np.uint8)
    out.end_reason = EndReason.MAX_STEP_REACHED
    return out


def record_rollout(
    recorder: SortieRecorder,
    rollout: Rollout,
    *,
    vehicle_id: int,
    scenario_id: int | None = None,
    ic_seed: int | None = None,
) -> int:
    """Record a rollout step by step, as the runner does; returns the sortie id."""
    sortie_id = recorder.start_sortie(
        vehicle_id=vehicle_id, scenario_id=scenario_id, ic_seed=ic_seed
    )
    for i, rec in enumerate(rollout.records):
        rgb = rollout.rgbs[i] if rollout.rgbs else None
        mask = rollout.masks[i] if rollout.masks else None
        recorder.record_step(sortie_id, rec, rgb=rgb, mask=mask)
    recorder.end_sortie(sortie_id, end_reason=rollout.end_reason, final_obs=rollout.final_obs)
    return sortie_id
