"""Online mode's fast path: the sortie's own candidate, fast-checked, swaps into that sortie
between two steps; a bad candidate is never swapped; the registry never makes it active,
so new sorties start from the promoted checkpoint only; the warm cache follows the active
checkpoint."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest
import sqlalchemy as sa
import torch

from core.buffer import HitlBuffer
from core.learn.gate_fast import FastCheckSettings
from core.learn.retrain_types import RetrainDivergedError, RetrainStats
from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import checkpoint_bytes, load_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.runner import LoopObserver, ScriptedDecider
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision, Execution, LoopStep
from server.online import OnlineRetrainer
from server.online_fast import CLOSED, SortieFastPath, product_default_learner
from storage.checkpoints import (
    GateNotPassedError,
    active_checkpoint,
    get_checkpoint,
    promote,
    register_candidate,
    trained_on,
)
from tests.server.sim_sortie import sim_sortie
from tests.server.worker.conftest import NOVICE, Store

# The store fixtures (the worker tests', novice active) come from tests/server/conftest.py.
pytestmark = [
    pytest.mark.parametrize("backend", ["sqlite"], indirect=True),
    pytest.mark.timeout(120),
]

# Two 30-step screen episodes: quick. Lenient where a test is about the swap, strict where
# it is about the refusal.
LENIENT = FastCheckSettings(screen_rivers=2, screen_ics=1, screen_steps=30, max_extra_violations=2)
STRICT = FastCheckSettings(screen_rivers=2, screen_ics=1, screen_steps=30, max_extra_violations=0)
# Nothing can refuse a finite candidate (for tests of what happens after a pass).
OPEN = FastCheckSettings(
    screen_rivers=2,
    screen_ics=1,
    screen_steps=30,
    max_extra_violations=2,
    max_mean_kl=1e6,
    label_margin=1e6,
)
# Only the flights can refuse: the divergence and label checks left wide open.
SCREEN_ONLY = FastCheckSettings(
    screen_rivers=2,
    screen_ics=1,
    screen_steps=30,
    max_extra_violations=0,
    max_mean_kl=1e6,
    label_margin=1e6,
)


class WaitsForUpdates:
    """The scripted overseer, who does not decide while a fast update is in progress (as a
    person may take a moment): each update lands mid-sortie however loaded the machine."""

    def __init__(self, inner: ScriptedDecider, online: OnlineRetrainer) -> None:
        self.inner, self.online = inner, online

    def decide(self, request: DecisionRequest) -> Decision:
        deadline = time.monotonic() + 90
        while self.online.fast_busy and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.inner.decide(request)


@dataclass
class Feeds(LoopObserver):
    """Hands each decided step to a fast path (what ``OnlineRetrainer.on_step`` does)."""

    fast: SortieFastPath

    def on_step(self, step: LoopStep, execution: Execution) -> None:
        self.fast.record(step)


@dataclass
class Swaps(LoopObserver):
    """The steps at which the loop swapped weights, and to which checkpoint."""

    at: list[tuple[int, int | None]] = field(default_factory=list)

    def on_swap(self, t: int, checkpoint_id: int | None) -> None:
        self.at.append((t, checkpoint_id))


def _recorded(store: Store, sortie_id: int) -> list[tuple[int, int | None]]:
    with store.sessions() as s:
        rows = s.execute(
            sa.text("SELECT t, checkpoint_id FROM steps WHERE sortie_id = :s ORDER BY t"),
            {"s": sortie_id},
        )
        return [(int(t), c) for t, c in rows]


def _fly(store: Store, tmp_path: Path, online_kw: dict, steps: int = 80):
    with sim_sortie(store, tmp_path, "sim-fast") as flight:
        online = OnlineRetrainer(
            store.sessions,
            flight.sortie_id,
            every=10,
            min_interventions=1,
            slot=flight.slot,
            data_dir=store.data_dir,
            queue_jobs=False,
            **online_kw,
        )
        swaps = Swaps()
        decider = WaitsForUpdates(ScriptedDecider(ScriptedOverseer(seed=0), flight.env), online)
        try:
            flight.fly(decider, [online, swaps], max_steps=steps)
        finally:
            online.close(wait_fast=True)
    return flight, online, swaps


def test_the_sorties_candidate_swaps_in_between_two_steps_and_stays_a_candidate(
    store: Store, tmp_path: Path
):
    flight, online, swaps = _fly(store, tmp_path, {"fast_settings": LENIENT})
    admitted = [u for u in online.fast_updates if u.offered]
    assert admitted, [u.to_dict() for u in online.fast_updates]
    first = admitted[0]
    assert first.passed and first.failures == [] and first.checkpoint_id is not None
    assert {"retrain", "check", "register", "offer"} <= set(first.stages_s)
    recorded = _recorded(store, flight.sortie_id)
    assert [t for t, _ in recorded] == list(range(len(recorded)))  # none lost or doubled
    # The first step proposed by the candidate comes after its trigger, at a swap the
    # loop made between two steps; every step before it was the novice's.
    t0 = next(t for t, c in recorded if c == first.checkpoint_id)
    assert t0 > first.t and (t0, first.checkpoint_id) in swaps.at
    assert all(c == store.novice_id for _, c in recorded[:t0])
    assert all(c in {u.checkpoint_id for u in admitted} for _, c in recorded[t0:])
    with store.sessions() as s:
        row = get_checkpoint(s, first.checkpoint_id)
        assert row.gate_report is None and row.parent_id == store.novice_id
        assert row.config["online_fast"]["check"]["passed"] is True
        assert flight.sortie_id in trained_on(s, row.id)
        # New sorties start from the active checkpoint: still the promoted novice, and
        # the fast candidate cannot become active without the full gate.
        active = active_checkpoint(s)
        assert active is not None and active.id == store.novice_id
        with pytest.raises(GateNotPassedError):
            promote(s, row.id)


def _crashing(
    parent: LoadedCheckpoint, buffer: HitlBuffer
) -> tuple[LoadedCheckpoint, RetrainStats]:
    """The product default's retrain, then a head that climbs on every state."""
    candidate, stats = product_default_learner(parent, buffer)
    last = [m for m in candidate.net.policy_head.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.bias[0] += 8.0
    return candidate, stats


def _diverging(
    parent: LoadedCheckpoint, buffer: HitlBuffer
) -> tuple[LoadedCheckpoint, RetrainStats]:
    raise RetrainDivergedError("policy loss is nan at epoch 1")


@pytest.mark.parametrize(
    ("learner", "settings", "refusal"),
    [
        (_crashing, SCREEN_ONLY, "screen_safety"),
        (_crashing, STRICT, "divergence"),
        (_diverging, STRICT, "losses_finite"),
    ],
)
def test_a_candidate_that_crashes_or_diverges_is_never_swapped(
    store: Store, tmp_path: Path, learner, settings, refusal: str
):
    with store.sessions() as s:
        before = s.scalar(sa.text("SELECT count(*) FROM checkpoints"))
    flight, online, swaps = _fly(
        store, tmp_path, {"fast_settings": settings, "fast_learner": learner}, steps=60
    )
    tried = [u for u in online.fast_updates if u.skipped is None]
    assert tried, [u.to_dict() for u in online.fast_updates]
    assert all(not u.passed and not u.offered and u.checkpoint_id is None for u in tried)
    assert all(any(f.startswith(refusal) for f in u.failures) for u in tried)
    assert swaps.at == [] and flight.slot.checkpoint_id == store.novice_id
    assert {c for _, c in _recorded(store, flight.sortie_id)} == {store.novice_id}
    with store.sessions() as s:  # nothing registered
        assert s.scalar(sa.text("SELECT count(*) FROM checkpoints")) == before


def test_the_warm_cache_follows_the_active_checkpoint(store: Store, tmp_path: Path):
    """After a promotion the next update rebuilds its cache from the new active checkpoint
    (its sorties read from the store, its file the parent); a candidate trained on the old
    parent is dropped, not offered."""
    with sim_sortie(store, tmp_path, "sim-cache") as flight:
        fast = SortieFastPath(
            store.sessions,
            flight.sortie_id,
            flight.slot,
            store.data_dir,
            settings=OPEN,
            min_labels=1,
        )
        fast.warm_up()
        assert "store_rebuild" in fast.warm_up_s  # the novice was trained on nothing
        decider = ScriptedDecider(ScriptedOverseer(seed=0), flight.env)
        flight.fly(decider, [Feeds(fast)], max_steps=40)
    net, meta = load_checkpoint(NOVICE)  # the novice's weights as another checkpoint
    data, sha = checkpoint_bytes(net, replace(meta, hyperparams={"copy": 1}))
    with store.sessions() as s:
        other = register_candidate(
            s, method="novice", config={}, sha256=sha, data=data, trained_on=store.trained
        )
        promote(s, other.id, override_reason="test: a promotion while the sortie flies")
        other_id = other.id
    update = fast.update(39)
    assert "store_rebuild" in update.stages_s
    assert update.steps == 40 + 40 * len(store.trained)  # this sortie + the new parent's data
    # Trained from the new parent; the slot still flies the old one (the watcher has not
    # delivered the promotion here): stale, dropped.
    assert update.passed and update.stale and not update.offered, update.to_dict()
    assert flight.slot.checkpoint_id == store.novice_id and not flight.slot.has_pending
    assert update.checkpoint_id is not None
    with store.sessions() as s:
        assert get_checkpoint(s, update.checkpoint_id).parent_id == other_id
    again = fast.update(39)
    assert "store_rebuild" not in again.stages_s  # cached now
    fast.close()  # the sortie ended: nothing more is trained or offered
    assert fast.update(39).skipped == CLOSED and not flight.slot.has_pending
