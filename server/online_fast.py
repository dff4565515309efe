"""Online mode's fast path: the sortie that produced the labels flies the new weights within
seconds, while the full gate still decides what the fleet and new sorties fly.

The worker path (``server.online``: a job, the worker's poll, the buffer rebuilt from the
store, the retrain, the full gate's paired flights, the promotion, the watcher's poll) takes
about a minute, almost all of it the full gate. The fast path does, on a thread of the
server beside the sortie's loop:

1. **warm cache** (built once per active checkpoint, off the trigger path): the episodes of
   the sorties the active checkpoint was trained on, read from the store once; the active
   checkpoint itself (its file verified), which is every fast candidate's parent; the
   screen's rivers and the parent's screen flights. This sortie's own steps are not read
   back from the store: the loop's observer hands each decided step over as it is
   recorded, with z_t (the frozen GRU's output, ``Proposal.features``);
2. **retrain** the parent on the cumulative buffer (``learner``; the product default);
3. **fast check** (``core.learn.gate_fast``): finite losses and weights, same
   architecture, unchanged GRU (the sortie's hidden state carries over), bounded KL to
   the parent on this sortie's states, this sortie's labels not unlearned, and a paired
   short-flight safety screen against the parent on held-out gate rivers;
4. **register** the admitted candidate (a registry row with its bytes, status candidate, no
   gate report: it cannot be promoted without the full gate or an audited override, and
   ``active_checkpoint`` never names it, so new sorties never start from it) so that every
   step it proposes is recorded with its id;
5. **offer** it to this sortie's ``PolicySlot`` only: the loop swaps it in between two
   steps.

Why this is safe: a fast candidate is always one bounded retrain from the checkpoint the
full gate passed (never a candidate of a candidate, so no drift accumulates unchecked);
what flies only this sortie, which an overseer is watching and can override at every step
(and where interventions keep teaching the next update); it is refused on any sign of a
blow-up or a crash; and promotion to the fleet is unchanged. When the active checkpoint
changes (a promotion reaches the sortie through the watcher), the cache is rebuilt from it
and a fast candidate trained on the old parent is dropped, not offered.

Relabels of the cached sorties made while the sortie flies are seen from the next active
checkpoint on (the full path reads them at once).
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from core.actions import NOOP
from core.buffer import HitlBuffer, HitlStep
from core.learn.gate_fast import (
    FAST_CHECK,
    FastCheckSettings,
    ScreenCache,
    SortieStates,
    fast_check,
    screen_specs,
)
from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS, product_default
from core.learn.retrain import retrain
from core.learn.retrain_types import RetrainDivergedError, RetrainStats
from core.learn.rollout import EnvFactory, make_env_factory
from core.learn.seeds import EpisodeSpec
from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import checkpoint_bytes
from core.runner import PolicySlot, SwapRefusedError
from core.runner.types import LoopStep
from server.checkpoint_files import load_registered
from storage.checkpoints import active_checkpoint, register_candidate, trained_on
from storage.dataset import build_buffer, sortie_river_seeds

log = logging.getLogger(__name__)

# (parent, cumulative buffer) -> (candidate, stats): the product default unless told.
Learner = Callable[[LoadedCheckpoint, HitlBuffer], tuple[LoadedCheckpoint, RetrainStats]]


def product_default_learner(
    parent: LoadedCheckpoint, buffer: HitlBuffer
) -> tuple[LoadedCheckpoint, RetrainStats]:
    """The product default's retrain (what ``spar worker`` runs when a job names none)."""
    method, config = product_default()
    return retrain(parent, buffer, method, config)


CLOSED = "online mode was switched off or the sortie ended"


@dataclass
class FastUpdate:
    """One trigger of the fast path: what it trained on, its stages and its verdict."""

    t: int
    stages_s: dict[str, float] = field(default_factory=dict)
    steps: int = 0  # of the cumulative buffer
    labels: int = 0
    skipped: str | None = None  # nothing was trained, and why
    passed: bool = False
    failures: list[str] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    checkpoint_id: int | None = None  # registered (only when admitted)
    offered: bool = False  # parked in the slot: flies from the next step on
    stale: bool = False  # the active checkpoint changed meanwhile: dropped

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return dict(self.__dict__)


@dataclass
class _Base:
    """The warm cache for one active checkpoint."""

    checkpoint_id: int
    sha256: str
    parent: LoadedCheckpoint
    sortie_ids: list[int]  # trained on, without this sortie
    episodes: list[list[HitlStep]]
    specs: list[EpisodeSpec]


class SortieFastPath:
    """Retrain, fast-check and swap into one sortie; ``record`` on the loop thread,
    ``warm_up`` and ``update`` on one background thread (never two at once)."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        sortie_id: int,
        slot: PolicySlot,
        data_dir: Path,
        *,
        settings: FastCheckSettings = FAST_CHECK,
        min_labels: int = PRODUCT_DEFAULT_MIN_INTERVENTIONS,
        learner: Learner = product_default_learner,
        requested_by_id: int | None = None,
        env_factory: EnvFactory | None = None,
    ) -> None:
        self.sessions, self.sortie_id, self.slot = sessions, sortie_id, slot
        self.data_dir, self.settings, self.min_labels = Path(data_dir), settings, min_labels
        self.learner, self.requested_by_id = learner, requested_by_id
        self.env_factory = env_factory or make_env_factory(settings.preset)
        self.screens = ScreenCache()
        self.updates: list[FastUpdate] = []
        self.warm_up_s: dict[str, float] = {}
        self._base: _Base | None = None
        self._mine: set[int] = set()  # candidates this path offered to the slot
        self._registered: dict[str, int] = {}  # sha256 -> id of the candidates it registered
        self.closed = False  # the sortie ended or online mode was switched off
        self._lock = threading.Lock()
        self._steps: list[HitlStep] = []
        self._features: list[np.ndarray] = []
        self._human: list[tuple[int, int, int, int]] = []
        self._labelled: list[bool] = []

    # -- the loop's thread ---------------------------------------------------------------
    def record(self, step: LoopStep) -> None:
        """Keep a decided step (an append: the loop thread never waits on the fast path)."""
        hitl = step.hitl
        z = step.proposal.features
        with self._lock:
            self._steps.append(hitl)
            self._features.append(
                z if z is not None else np.full(self.slot.net.cfg.latent_dim, np.nan)
            )
            self._labelled.append(hitl.is_label and not hitl.excluded)
            self._human.append(hitl.human_action or hitl.agent_action)

    def close(self) -> None:
        """Start nothing more, offer nothing more; let the cache go (any thread)."""
        self.closed = True
        self._base = None

    # -- the fast path's thread ----------------------------------------------------------
    def warm_up(self) -> dict[str, float]:
        """Fill the cache for the active checkpoint (and fly its screen) ahead of a trigger."""
        t0 = time.perf_counter()
        with self.sessions() as session:
            base = self._current_base(session, self.warm_up_s)
        if base is not None and not self.closed:
            t1 = time.perf_counter()
            self.screens.reference(
                self.env_factory, base.parent.net, base.sha256, base.specs, self.settings
            )
            self.warm_up_s["screen_parent"] = round(time.perf_counter() - t1, 4)
            self._warm_learner(base)
        self.warm_up_s["total"] = round(time.perf_counter() - t0, 4)
        return self.warm_up_s

    def _warm_learner(self, base: _Base) -> None:
        """Run the learner once on the cached episodes and throw the result away: the first
        retrain of a process pays torch's one-time costs (the autograd engine's threads,
        the optimiser's kernels, allocator growth), measured at 1.4 s more than the next
        one at a 6,000-step buffer; paid here, off the trigger path, not by the first
        update the overseer waits for."""
        if not base.episodes:
            return
        t0 = time.perf_counter()
        try:
            self.learner(base.parent, HitlBuffer(list(base.episodes)))
        except (RetrainDivergedError, ValueError) as exc:  # nothing to learn yet: fine
            log.debug("sortie %s: learner warm-up skipped: %s", self.sortie_id, exc)
        self.warm_up_s["learner"] = round(time.perf_counter() - t0, 4)

    def update(self, t: int) -> FastUpdate:
        """One trigger at step ``t``: retrain, check, register and offer (or say why not)."""
        up = FastUpdate(t)
        self.updates.append(up)
        mark = time.perf_counter()

        def stage(name: str) -> None:
            nonlocal mark
            now = time.perf_counter()
            up.stages_s[name] = round(now - mark, 4)
            mark = now

        if self.closed:
            up.skipped = CLOSED
            return up
        with self.sessions() as session:
            base = self._current_base(session, up.stages_s)
        stage("cache")
        if base is None:
            up.skipped = "no active checkpoint to start from"
            return up
        with self._lock:
            own = list(self._steps)
            states = SortieStates(
                features=np.asarray(self._features, dtype=np.float32),
                labelled=np.asarray(self._labelled, dtype=bool),
                human=np.asarray(self._human, dtype=np.int64),
            )
        buffer = HitlBuffer([*base.episodes, own]) if own else HitlBuffer(list(base.episodes))
        up.steps = buffer.n_steps
        up.labels = sum(1 for s in buffer.steps() if s.is_label and not s.excluded)
        stage("snapshot")
        if up.labels < self.min_labels:
            up.skipped = (
                f"{up.labels} labels in the cumulative buffer, the floor is {self.min_labels}"
            )
            return up
        try:
            candidate, stats = self.learner(base.parent, buffer)
            losses = list(stats.loss_per_epoch)
        except RetrainDivergedError as exc:  # refused like a non-finite loss in the gate
            stage("retrain")
            up.failures = [f"losses_finite: {exc}"]
            return up
        stage("retrain")
        if self.closed:
            up.skipped = CLOSED
            return up
        report = fast_check(
            candidate=candidate.net,
            loss_per_epoch=losses,
            parent=base.parent.net,
            parent_sha256=base.sha256,
            flying=self.slot.net,
            states=states,
            env_factory=self.env_factory,
            specs=base.specs,
            settings=self.settings,
            cache=self.screens,
        )
        stage("check")
        up.passed, up.failures, up.figures = report.passed, report.failures, report.figures
        up.figures["check_s"] = report.seconds
        if not report.passed:
            log.warning(
                "sortie %s: online candidate at step %s refused: %s", self.sortie_id, t, up.failures
            )
            return up
        up.checkpoint_id = self._register(base, candidate, stats, report.to_dict(), t)
        stage("register")
        up.offered, up.stale = self._offer(base, candidate, up.checkpoint_id)
        stage("offer")
        return up

    def _current_base(self, session: Session, stages: dict[str, float]) -> _Base | None:
        """The cache for the active checkpoint, rebuilt when it changed."""
        row = active_checkpoint(session)
        if row is None:
            return None
        if self._base is not None and self._base.checkpoint_id == row.id:
            return self._base
        t0 = time.perf_counter()
        ids = [i for i in trained_on(session, row.id) if i != self.sortie_id]
        episodes = build_buffer(session, ids).episodes if ids else []
        t1 = time.perf_counter()
        parent = load_registered(session, row, self.data_dir)
        rivers = sortie_river_seeds(session, [*ids, self.sortie_id])
        self._base = _Base(
            row.id, row.sha256, parent, ids, episodes, screen_specs(self.settings, rivers)
        )
        stages["store_rebuild"] = round(t1 - t0, 4)
        stages["parent_load"] = round(time.perf_counter() - t1, 4)
        return self._base

    def _register(
        self,
        base: _Base,
        candidate: LoadedCheckpoint,
        stats: RetrainStats,
        report: dict[str, Any],
        t: int,
    ) -> int:
        data, sha = checkpoint_bytes(candidate.net, candidate.meta)
        if sha in self._registered:  # the same data and parent again: the same weights
            return self._registered[sha]
        with self.sessions() as session:
            row = register_candidate(
                session,
                method=stats.method,
                config={
                    "retrain": dict(candidate.meta.hyperparams),
                    "net": candidate.net.cfg.to_dict(),
                    "data": candidate.meta.data,
                    "online_fast": {
                        "sortie_id": self.sortie_id,
                        "t": t,
                        "check": report,
                        "settings": self.settings.to_dict(),
                    },
                },
                sha256=sha,
                data=data,  # in the database with the row, as the worker stores its own
                metrics=stats.to_dict(),
                parent_id=base.checkpoint_id,
                trained_on=[*base.sortie_ids, self.sortie_id],
                actor_id=self.requested_by_id,
            )
            self._registered[sha] = int(row.id)
            return int(row.id)

    def _offer(
        self, base: _Base, candidate: LoadedCheckpoint, checkpoint_id: int
    ) -> tuple[bool, bool]:
        """Park the candidate in this sortie's slot, unless the weights it replaces are no
        longer the parent's line (a promotion arrived meanwhile). (offered, stale)"""
        if self.closed:  # the sortie ended or online mode is off: nothing new flies
            return False, True
        with self.sessions() as session:
            row = active_checkpoint(session)
        flying = self.slot.checkpoint_id
        if (
            row is None
            or row.id != base.checkpoint_id
            or self.slot.has_pending
            or (flying != base.checkpoint_id and flying not in self._mine)
        ):
            log.info("sortie %s: online candidate %s dropped: stale", self.sortie_id, checkpoint_id)
            return False, True
        net = copy.deepcopy(candidate.net).eval()
        net.act(np.zeros(net.cfg.obs_dim, dtype=np.float32), NOOP, greedy=True)  # warm snapshot
        try:
            self.slot.offer(net, checkpoint_id)
        except SwapRefusedError as exc:
            log.error("sortie %s: online candidate refused by the slot: %s", self.sortie_id, exc)
            return False, False
        self._mine.add(checkpoint_id)
        return True, False
