"""Hot-swap into running loops: a promotion mid-step, a corrupt file, a mismatched one."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
import torch
from sqlalchemy import select

from core.model.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
from core.model.config import RiverNetConfig
from core.model.river_net import RiverNet
from core.overseer.scripted import ScriptedOverseer
from core.runner import PolicySlot, ScriptedDecider
from core.runner.interfaces import DecisionRequest
from core.runner.types import Decision
from server.swap import ActiveCheckpointWatcher, CheckpointSwapper
from storage.checkpoints import promote, register_candidate, set_gate_report
from storage.models import Step
from storage.sorties import count_steps
from tests.server.sim_sortie import sim_sortie
from tests.server.worker.conftest import NOVICE, Store

# The store fixtures (the worker tests', novice active) come from tests/server/conftest.py.
pytestmark = pytest.mark.parametrize("backend", ["sqlite"], indirect=True)


def _gated_candidate(store: Store, tmp_path: Path, name: str = "candidate") -> int:
    net, _ = load_checkpoint(NOVICE)
    with torch.no_grad():
        for p in net.policy_head.parameters():
            p.add_(0.05 * torch.randn_like(p))
    path = tmp_path / f"{name}.pt"
    sha = save_checkpoint(path, net, CheckpointMeta(method="SPAR-HA"))
    with store.sessions() as s:
        row = register_candidate(
            s, method="SPAR-HA", config={}, sha256=sha, path=str(path), parent_id=store.novice_id
        )
        set_gate_report(s, row.id, {"passed": True, "failures": []})
        return row.id


class PromoteDuringStep:
    """Scripted decisions; at step ``at`` the decision waits until a promotion reached the
    slot, so the promote happens while that step is open."""

    def __init__(self, inner: ScriptedDecider, at: int, promote_now, slot: PolicySlot) -> None:
        self.inner, self.at, self.promote_now, self.slot = inner, at, promote_now, slot

    def decide(self, request: DecisionRequest) -> Decision:
        if request.t == self.at:
            self.promote_now()
            for _ in range(200):  # the watcher polls every 10 ms
                if self.slot.has_pending:
                    break
                threading.Event().wait(0.01)
            assert self.slot.has_pending, "the promotion never reached the slot"
        return self.inner.decide(request)


def test_a_promote_during_a_step_swaps_at_the_next_step_with_no_step_lost_or_doubled(
    store, tmp_path
):
    candidate_id = _gated_candidate(store, tmp_path)
    with sim_sortie(store, tmp_path, "sim-swap") as flight:
        sortie_id, slot = flight.sortie_id, flight.slot
        swapper = CheckpointSwapper(lambda: [slot])
        watcher = ActiveCheckpointWatcher(store.sessions, swapper, interval_s=0.01)
        watcher.start()

        def promote_now() -> None:
            with store.sessions() as s:
                promote(s, candidate_id)

        decider = PromoteDuringStep(
            ScriptedDecider(ScriptedOverseer(seed=0), flight.env),
            at=3,
            promote_now=promote_now,
            slot=slot,
        )
        try:
            flown = flight.fly(decider, max_steps=8).steps
        finally:
            watcher.stop()
    assert flown >= 5, "the episode ended before the swap could be seen"
    with store.sessions() as s:
        assert count_steps(s, sortie_id) == flown  # none lost, none doubled
        rows = s.execute(
            select(Step.t, Step.checkpoint_id).where(Step.sortie_id == sortie_id).order_by(Step.t)
        ).all()
    assert [t for t, _ in rows] == list(range(flown))
    assert [c for _, c in rows] == [store.novice_id] * 4 + [candidate_id] * (flown - 4)
    assert [r.checkpoint_id for r in swapper.history] == [candidate_id]
    assert swapper.history[0].ok and swapper.history[0].offered == 1


def test_a_corrupt_or_mismatched_file_is_refused_and_the_slot_keeps_its_weights(store, tmp_path):
    net, meta = load_checkpoint(NOVICE)
    assert meta.sha256 is not None
    slot = PolicySlot(net, store.novice_id)
    swapper = CheckpointSwapper(lambda: [slot])
    corrupt = tmp_path / "corrupt.pt"
    raw = bytearray(NOVICE.read_bytes())
    raw[-20] ^= 0x01
    corrupt.write_bytes(bytes(raw))
    result = swapper.deliver(checkpoint_id=7, path=corrupt, sha256=meta.sha256)
    assert not result.ok and "sha256 mismatch" in (result.error or "")
    assert not slot.has_pending and slot.net is net and slot.checkpoint_id == store.novice_id

    other = tmp_path / "other.pt"
    other_sha = save_checkpoint(other, RiverNet(RiverNetConfig(latent_dim=32)), CheckpointMeta())
    assert swapper.deliver(checkpoint_id=8, path=other, sha256=meta.sha256).error is not None
    result = swapper.deliver(checkpoint_id=8, path=other, sha256=other_sha)
    assert result.offered == 0 and len(result.refused) == 1  # another architecture
    assert "another architecture" in result.refused[0]
    assert not slot.has_pending and slot.net is net
