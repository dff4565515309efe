"""The online deployment scenario: the paper's field protocol, in simulation.

Five battery-limited sorties fly consecutive stretches of one river (sortie k starts at
the k-th of five evenly spaced points along its first 85 %, on the centre line, heading
downstream). With learning, SPAR-H retrains every ``retrain_every`` steps on the steps
of that window when the window holds at least one intervention (no intervention, no
retrain), and the new weights fly from the next step on; weights carry over to the next
sortie. The baseline flies the novice without learning from the same starts, with the
same overseer and the same sampling streams.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.paper.protocol import ProtocolSettings
from bench.paper.seeding import online_river_seed, stream_seed, torch_generator
from core.actions import NOOP, Action
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, retrain
from core.model.checkpoint import Checkpoint, load_checkpoint
from core.overseer import ScriptedOverseer
from core.sim import InitialCondition, River, RiverConfig, RiverEnv

SPAWN_ALTITUDE_M = 8.0
BRIDGE_CLEARANCE_M = 15.0
BANK_STRIDE = 8  # keep every 8th centre-line sample (4 m) of the banks for the map


@dataclass
class HitlEpisode:
    """One flown HITL episode: the decided steps, the track and how it ended."""

    steps: list[HitlStep]
    xy: list[list[float]]
    reward: float
    end_reason: str
    retrains: int = 0


WindowHook = Callable[[list[HitlStep], Checkpoint], Checkpoint | None]


def fly_hitl(
    env: RiverEnv,
    checkpoint: Checkpoint,
    overseer: ScriptedOverseer,
    ic: InitialCondition,
    *,
    reset_seed: int,
    generator: torch.Generator,
    every: int | None = None,
    on_window: WindowHook | None = None,
) -> tuple[HitlEpisode, Checkpoint]:
    """Fly one HITL episode from ``ic`` until it ends: the policy proposes, the overseer
    approves or overrides, the executed action moves the drone.

    With ``every`` and ``on_window``, after every ``every`` steps (and at the end) the
    hook gets that window's steps and may return a new checkpoint, which flies from the
    next step on with the same hidden state (the GRU is frozen while retraining). The
    terminal transition of an unhandled safety violation is marked ``excluded``.
    """
    obs, info = env.reset(seed=reset_seed, options={"ic": ic})
    h: torch.Tensor | None = None
    prev: Action = NOOP
    steps: list[HitlStep] = []
    window: list[HitlStep] = []
    xy: list[list[float]] = []
    total = 0.0
    retrains = 0
    while True:
        proposal = checkpoint.net.act(obs, prev, h, generator=generator)
        decision = overseer.decide(env, proposal.action, steps)
        human = decision.human_action if decision.intervene else None
        executed = human if human is not None else proposal.action
        next_obs, reward, terminated, truncated, info = env.step(executed)
        done = bool(terminated or truncated)
        total += float(reward)
        end = info["end_reason"]
        # The overseer let the agent's own action run into a safety ending: the paper
        # keeps it out of retraining.
        unhandled = done and human is None and end is not None and end.is_safety_violation
        step = HitlStep(
            obs=obs.astype(np.uint8),
            agent_action=proposal.action,
            human_action=human,
            executed_action=executed,
            intervened=human is not None,
            label=decision.label,
            agent_logp=proposal.logp,
            true_reward=float(reward),
            done=done,
            end_reason=end,
            excluded=bool(unhandled),
        )
        steps.append(step)
        window.append(step)
        x, y, _z, _yaw = info["pose"]
        xy.append([float(x), float(y)])
        # The encoder's previous-action input is a^e_{t-1} as recorded in the buffer.
        obs, prev, h = next_obs, executed, proposal.h
        if on_window is not None and every is not None and (len(window) == every or done):
            new = on_window(window, checkpoint)
            if new is not None:
                checkpoint = new
                retrains += 1
            window = []
        if done:
            return HitlEpisode(steps, xy, total, str(end), retrains), checkpoint


def sortie_starts(river: River, n_sorties: int) -> list[InitialCondition]:
    """Start poses of the sorties: evenly spaced along the first 85 %, clear of bridges."""
    starts = []
    for k in range(n_sorties):
        s = 5.0 + k * 0.85 * river.length_m / n_sorties
        for b in river.bridges:
            # Never start under or just before a deck: move past it.
            if abs(s - b.s_m) < b.half_length_m + BRIDGE_CLEARANCE_M:
                s = b.s_m + b.half_length_m + BRIDGE_CLEARANCE_M
        starts.append(InitialCondition.on_river(river, s, z_m=SPAWN_ALTITUDE_M))
    return starts


def _banks(river: River) -> dict[str, list[list[float]]]:
    return {
        "left_bank": river.left_bank[::BANK_STRIDE].tolist(),
        "right_bank": river.right_bank[::BANK_STRIDE].tolist(),
    }


def fly_sorties(
    seed: int,
    env: RiverEnv,
    novice: Checkpoint,
    starts: list[InitialCondition],
    *,
    learn: bool,
    settings: ProtocolSettings,
    retrain_config: RetrainConfig,
) -> dict[str, Any]:
    """Fly every sortie in order with the scripted overseer; SPAR-H online when ``learn``."""
    assert settings.online is not None

    def retrain_on_window(window: list[HitlStep], current: Checkpoint) -> Checkpoint | None:
        # Field protocol: a window without an intervention triggers no retrain.
        if not any(s.intervened and not s.excluded for s in window):
            return None
        new, _ = retrain(current, HitlBuffer([list(window)]), Method.SPAR_H, retrain_config)
        new.net.eval()
        return new

    checkpoint = novice
    sorties: list[dict[str, Any]] = []
    overseer_config = settings.overseer_config()
    for k, ic in enumerate(starts):
        # Both arms meet the same overseer stream and the same sampling stream per sortie.
        overseer = ScriptedOverseer(overseer_config, seed=stream_seed(seed, "online-overseer", k))
        episode, checkpoint = fly_hitl(
            env,
            checkpoint,
            overseer,
            ic,
            reset_seed=stream_seed(seed, "online-reset", k),
            generator=torch_generator(seed, "online", k),
            every=settings.online.retrain_every,
            on_window=retrain_on_window if learn else None,
        )
        flags = [s.intervened for s in episode.steps]
        n = len(flags)
        sorties.append(
            {
                "sortie": k,
                "steps": n,
                "interventions": int(sum(flags)),
                "intervention_rate": sum(flags) / n,
                "reward": episode.reward,
                "end_reason": episode.end_reason,
                "retrains": episode.retrains,
                "intervened": flags,
                "xy": episode.xy,
            }
        )
    steps = sum(s["steps"] for s in sorties)
    interventions = sum(s["interventions"] for s in sorties)
    return {
        "sorties": sorties,
        "steps": steps,
        "interventions": interventions,
        "intervention_rate": interventions / steps,
        "reward": sum(s["reward"] for s in sorties),
        "retrains": sum(s["retrains"] for s in sorties),
    }


def run_online(seed: int, novice_path: Path, settings: ProtocolSettings) -> dict[str, Any]:
    """The online scenario of run seed ``seed``: SPAR-H online and the novice baseline."""
    if settings.online is None:
        raise ValueError("run_online needs settings.online")
    torch.manual_seed(stream_seed(seed, "online"))
    river_seed = online_river_seed(seed)
    o = settings.online
    env = RiverEnv(
        RiverConfig(preset=settings.preset, river_seed=river_seed, max_steps=o.sortie_steps)
    )
    starts = sortie_starts(env.river, o.n_sorties)
    novice = load_checkpoint(novice_path)
    novice.net.eval()
    retrain_config = RetrainConfig()
    arms = {
        arm: fly_sorties(
            seed,
            env,
            novice,
            starts,
            learn=learn,
            settings=settings,
            retrain_config=retrain_config,
        )
        for arm, learn in (("spar_h", True), ("novice", False))
    }
    return {
        "seed": seed,
        "river_seed": river_seed,
        "settings": asdict(o),
        "starts": [{"x": s.x, "y": s.y, "z": s.z, "yaw": s.yaw} for s in starts],
        "river": _banks(env.river),
        **arms,
    }
