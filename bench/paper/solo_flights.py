"""Evaluation flights: a checkpoint, the novice or the overseer flying alone on a seed's ICs.

Evaluation flies the plain policy, no overseer, ``eval_episodes`` sampled episodes per
(checkpoint, IC). Policy sampling is seeded per (seed, IC, repeat), identical for every
method and the novice (common random numbers), so two checkpoints that propose the same
actions fly the same episodes, and the first k episodes of a longer evaluation are the
evaluation at k.

Where a caller passes an ``EndTally``, every flight also counts how it ended (a
``core.end_reasons.EndReason`` value), so a report can say how a policy fails, not only
how far it flies.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.paper.protocol import HitlData, ProtocolSettings, extra_eval, load_net, make_env
from bench.paper.seeding import stream_seed
from core.end_reasons import EndReason
from core.model import RiverNet
from core.overseer import ScriptedOverseer
from core.runner import Unreviewed, fly_episode, sim_rig
from core.runner.pilots import overseer_alone, stand_in_policy
from core.sim import RiverEnv

EndTally = Counter[str]  # end reason (``EndReason`` value) -> episodes that ended so
UNENDED = "none"  # an episode the loop stopped with no end reason recorded
# The sampling stream (``stream_seed`` name) of each IC set's evaluation flights.
EVAL_STREAMS = {"final": "eval", "heldout": "heldout-eval"}


def end_name(reason: EndReason | None) -> str:
    """A flight's ending as a tally counts it."""
    return reason.value if reason is not None else UNENDED


def count_end(ends: EndTally | None, reason: EndReason | None) -> None:
    """Count one flight's ending into ``ends`` (nothing when no tally is kept)."""
    if ends is not None:
        ends[end_name(reason)] += 1


def eval_ics(hitl: HitlData, where: str) -> tuple[int, Sequence[int]]:
    """The river seed and the IC seeds of an IC set: ``final`` (the seed's training ICs)
    or ``heldout``."""
    if where == "heldout":
        return hitl.heldout_river_seed, hitl.heldout_ic_seeds
    return hitl.river_seed, hitl.ic_seeds


def eval_seeds(hitl: HitlData, where: str, i: int, episodes: int) -> list[int]:
    """The policy-sampling seeds of the evaluation flights from IC ``i`` of ``where``."""
    return [stream_seed(hitl.seed, EVAL_STREAMS[where], i, r) for r in range(episodes)]


def _alone_rewards(
    env: RiverEnv,
    net: RiverNet,
    ic_seed: int,
    seeds: Sequence[int],
    greedy: bool,
    ends: EndTally | None = None,
) -> list[float]:
    """Episodic rewards of ``net`` flying alone from ``ic_seed``, one episode per seed."""
    out = []
    for seed in seeds:
        rig = sim_rig(env, Unreviewed(), ic_seed=ic_seed)
        episode = fly_episode(rig, net, seed=seed, greedy=greedy)
        count_end(ends, episode.end_reason)
        out.append(episode.total_reward)
    return out


def evaluate_episodes_on_ic(
    env: RiverEnv,
    net: RiverNet,
    hitl: HitlData,
    i: int,
    settings: ProtocolSettings,
    ends: EndTally | None = None,
) -> list[float]:
    """Episodic rewards of ``net`` flying alone (no overseer) from the seed's IC ``i``, one
    per each of ``settings.eval_episodes`` episodes, in stream order.

    The sampling seeds depend on (seed, IC, repeat) only: every method and the novice
    meet the same random numbers on the same IC, and the first k episodes of a longer
    evaluation are the evaluation at k (so it can sit beside one flown with k).
    """
    seeds = eval_seeds(hitl, "final", i, settings.eval_episodes)
    return _alone_rewards(env, net, hitl.ic_seeds[i], seeds, settings.eval_greedy, ends)


def evaluate_on_ic(
    env: RiverEnv,
    net: RiverNet,
    hitl: HitlData,
    i: int,
    settings: ProtocolSettings,
    ends: EndTally | None = None,
) -> float:
    """Mean episodic reward of ``net`` alone from IC ``i`` (``evaluate_episodes_on_ic``)."""
    return float(np.mean(evaluate_episodes_on_ic(env, net, hitl, i, settings, ends)))


def evaluate_heldout_episodes(
    net: RiverNet, hitl: HitlData, settings: ProtocolSettings, ends: EndTally | None = None
) -> list[list[float]]:
    """Episodic rewards of ``net`` alone on each held-out IC (a river no one trained on),
    ``settings.eval_episodes`` per IC in stream order.

    Sampling streams depend on (seed, held-out IC, repeat) only, as in ``evaluate_on_ic``.
    """
    river, ic_seeds = eval_ics(hitl, "heldout")
    env = make_env(river, settings)
    return [
        _alone_rewards(
            env,
            net,
            ic_seed,
            eval_seeds(hitl, "heldout", i, settings.eval_episodes),
            settings.eval_greedy,
            ends,
        )
        for i, ic_seed in enumerate(ic_seeds)
    ]


def evaluate_heldout(
    net: RiverNet, hitl: HitlData, settings: ProtocolSettings, ends: EndTally | None = None
) -> list[float]:
    """Mean episodic reward of ``net`` alone on each held-out IC
    (``evaluate_heldout_episodes``)."""
    return [float(np.mean(r)) for r in evaluate_heldout_episodes(net, hitl, settings, ends)]


def evaluate_novice(
    hitl: HitlData, novice_path: Path, settings: ProtocolSettings
) -> dict[str, Any]:
    """The baseline: the novice on each of the seed's ICs (the mean, and every episode)
    and on the held-out ICs."""
    net = load_net(novice_path)
    env = make_env(hitl.river_seed, settings)
    episodes = [evaluate_episodes_on_ic(env, net, hitl, i, settings) for i in range(len(hitl.ics))]
    return {
        "ics": [float(np.mean(e)) for e in episodes],
        "ics_episodes": episodes,
        "heldout": evaluate_heldout(net, hitl, extra_eval(settings)),
    }


def run_overseer_alone(hitl: HitlData, settings: ProtocolSettings) -> dict[str, Any]:
    """The ceiling of the overseer flying alone (its search's best action at every step)
    on the seed's ICs and held-out ICs. Every overseer model shares this search, so one
    run per seed serves them all; it is deterministic, one episode per IC. Also how each
    set's flights ended (``end_reasons``: reason -> episodes)."""
    env = make_env(hitl.river_seed, settings)
    env_h = make_env(hitl.heldout_river_seed, settings)
    overseer = ScriptedOverseer(settings.overseer_config(), seed=stream_seed(hitl.seed, "alone"))
    pilot = overseer_alone(overseer)
    ends: dict[str, EndTally] = {"final": Counter(), "heldout": Counter()}

    def reward(env: RiverEnv, ic_seed: int, where: str) -> float:
        episode = fly_episode(sim_rig(env, pilot, ic_seed=ic_seed), stand_in_policy())
        count_end(ends[where], episode.end_reason)
        return episode.total_reward

    return {
        "final": [reward(env, s, "final") for s in hitl.ic_seeds],
        "heldout": [reward(env_h, s, "heldout") for s in hitl.heldout_ic_seeds],
        "end_reasons": {w: dict(c) for w, c in ends.items()},
    }
