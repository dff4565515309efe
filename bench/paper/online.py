"""The online deployment scenario: the paper's field protocol, in simulation.

Five battery-limited sorties fly consecutive stretches of one river (sortie k starts at
the k-th of five evenly spaced points along its first 85 %, on the centre line, heading
downstream). With learning, a method retrains every ``retrain_every`` steps on the steps
of that window when the window holds at least one intervention (no intervention, no
retrain), and the new weights fly from the next step on; weights carry over to the next
sortie. Three arms fly the same starts with the same overseer and sampling streams:
SPAR-H with the retrain config the bench was given, the product default
(``core.learn.product_default``) with its own config, the product default *with queries*
(its rule, label budget and gap per sortie; every retrain on the cumulative buffer of
the sorties so far, as the product's online mode does; triggered by any label in the
window), and the novice without learning.
Each overseer model of the run (conservative, attentive) flies all three arms.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from bench.paper.protocol import ProtocolSettings, make_overseer, method_config
from bench.paper.seeding import online_river_seed, stream_seed
from core.buffer import HitlBuffer, HitlStep
from core.learn import Method, RetrainConfig, product_default, retrain
from core.learn.product_default import product_default_queries
from core.model.checkpoint import Checkpoint, load_checkpoint
from core.overseer import ScriptedOverseer
from core.queries import QueryPlanner, QuerySettings
from core.runner import Execution, LoopObserver, LoopStep, ScriptedDecider, fly_episode, sim_rig
from core.runner.interfaces import Decider
from core.runner.querying import with_queries
from core.sim import InitialCondition, River, RiverConfig, RiverEnv

# Arm name -> the method it retrains with (None: the novice, no learning).
ONLINE_ARMS: dict[str, str | None] = {
    "spar_h": Method.SPAR_H.value,
    "default": product_default()[0].value,
    "default_queries": product_default()[0].value,
    "novice": None,
}
# Arms that also ask queries (the product default's rule, budget and gap, per sortie) and
# retrain on the cumulative buffer of labels so far, as the product's online mode does.
QUERYING_ARMS = frozenset({"default_queries"})
SPAWN_ALTITUDE_M = 8.0
BRIDGE_CLEARANCE_M = 15.0
BANK_STRIDE = 8  # keep every 8th centre-line sample (4 m) of the banks for the map


WindowHook = Callable[[list[HitlStep], Checkpoint], Checkpoint | None]


class SortieWatcher(LoopObserver):
    """A ``LoopObserver`` of one sortie: keeps the track and retrains in flight.

    With ``every`` and ``on_window``, after every ``every`` steps (and at the end) the
    hook gets that window's steps and the current checkpoint and may return a new one;
    its weights are loaded in place into the flown net (``checkpoint.net``), so they
    propose from the next step on with the same GRU hidden state (the encoder is frozen
    while retraining, so the state stays valid). The flown net must therefore be one
    this sortie may modify; ``checkpoint`` is the one flown at the end (same net, latest
    meta), ``xy`` the track (one point per step), ``retrains`` how many swaps happened.
    """

    def __init__(
        self, checkpoint: Checkpoint, every: int | None = None, on_window: WindowHook | None = None
    ) -> None:
        self.checkpoint = checkpoint
        self.every = every
        self.on_window = on_window
        self.window: list[HitlStep] = []
        self.xy: list[list[float]] = []
        self.retrains = 0

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        """Record the step's pose; at a window's end, retrain and swap the weights in."""
        x, y, _z, _yaw = execution.info["pose"]
        self.xy.append([float(x), float(y)])
        if self.on_window is None or self.every is None:
            return
        self.window.append(step.hitl)
        if len(self.window) == self.every or step.hitl.done:
            new = self.on_window(self.window, self.checkpoint)
            if new is not None:
                net = self.checkpoint.net
                net.load_state_dict(new.net.state_dict())  # in place: the next act sees it
                self.checkpoint = Checkpoint(net, new.meta)
                self.retrains += 1
            self.window = []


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
    method: str | None,
    settings: ProtocolSettings,
    retrain_config: RetrainConfig,
    overseer_model: str = "conservative",
    queries: QuerySettings | None = None,
) -> dict[str, Any]:
    """Fly every sortie in order with the overseer model; retrain online with ``method``
    (None: the novice, no learning). With ``queries`` each sortie also asks (a fresh
    planner per sortie) and every retrain takes the cumulative buffer of the sorties so
    far (the product's online mode), triggered by any label in the window."""
    assert settings.online is not None
    learn = method is not None
    done: list[list[HitlStep]] = []  # finished sorties (cumulative mode)
    current_sortie: list[HitlStep] = []

    def retrain_on_window(window: list[HitlStep], current: Checkpoint) -> Checkpoint | None:
        if method is None:
            return None
        if queries is None:
            # Field protocol: a window without an intervention triggers no retrain.
            if not any(s.intervened and not s.excluded for s in window):
                return None
            buffer = HitlBuffer([list(window)])
        else:
            current_sortie.extend(window)
            if not any(s.is_label and not s.excluded for s in window):
                return None
            buffer = HitlBuffer([*done, list(current_sortie)])
        new, _ = retrain(current, buffer, method, retrain_config)
        new.net.eval()
        return new

    # Retraining loads weights in place into the flown net: a learning arm flies a copy.
    checkpoint = Checkpoint(copy.deepcopy(novice.net), novice.meta) if learn else novice
    sorties: list[dict[str, Any]] = []
    for k, ic in enumerate(starts):
        # Every arm meets the same overseer stream and the same sampling stream per sortie.
        overseer: ScriptedOverseer = make_overseer(
            overseer_model, settings, stream_seed(seed, "online-overseer", k)
        )
        watcher = SortieWatcher(
            checkpoint, settings.online.retrain_every, retrain_on_window if learn else None
        )
        reset_seed = stream_seed(seed, "online-reset", k)
        decider: Decider = ScriptedDecider(overseer, env)
        planner = None
        if queries is not None:
            planner = QueryPlanner(queries, stream_seed(seed, "online-queries", k))
            decider = with_queries(decider, planner)
        rig = sim_rig(env, decider, ic=ic, reset_seed=reset_seed)
        episode = fly_episode(
            rig, checkpoint.net, observers=[watcher], seed=stream_seed(seed, "online", k)
        )
        checkpoint = watcher.checkpoint
        if current_sortie:
            done.append(list(current_sortie))
            current_sortie.clear()
        flags = [s.intervened for s in episode.history]
        n = len(flags)
        sorties.append(
            {
                "sortie": k,
                "steps": n,
                "interventions": int(sum(flags)),
                "intervention_rate": sum(flags) / n,
                "reward": episode.total_reward,
                "end_reason": str(episode.end_reason),
                "retrains": watcher.retrains,
                "answered_queries": planner.answered if planner is not None else 0,
                "intervened": flags,
                "xy": watcher.xy,
            }
        )
    steps = sum(s["steps"] for s in sorties)
    interventions = sum(s["interventions"] for s in sorties)
    last_two = sorties[-2:]
    return {
        "last_two_sorties_rate": sum(s["interventions"] for s in last_two)
        / sum(s["steps"] for s in last_two),
        "sorties": sorties,
        "steps": steps,
        "interventions": interventions,
        "intervention_rate": interventions / steps,
        "reward": sum(s["reward"] for s in sorties),
        "retrains": sum(s["retrains"] for s in sorties),
    }


def run_online(
    seed: int, novice_path: Path, settings: ProtocolSettings, retrain_config: RetrainConfig
) -> dict[str, Any]:
    """The online scenario of run seed ``seed``: every arm under every overseer model.

    SPAR-H retrains with ``retrain_config`` (the bench's), the product default with its own.
    """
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
    models: dict[str, Any] = {}
    for model in o.overseer_models:
        models[model] = {
            arm: fly_sorties(
                seed,
                env,
                novice,
                starts,
                method=method,
                settings=settings,
                retrain_config=method_config(method, retrain_config) if method else retrain_config,
                overseer_model=model,
                queries=product_default_queries() if arm in QUERYING_ARMS else None,
            )
            for arm, method in ONLINE_ARMS.items()
        }
    return {
        "seed": seed,
        "river_seed": river_seed,
        "settings": asdict(o),
        "starts": [{"x": s.x, "y": s.y, "z": s.z, "yaw": s.yaw} for s in starts],
        "river": _banks(env.river),
        "overseers": models,
    }
