"""A corrupt checkpoint is never made active, and readiness says when the active one cannot
load (the issue's D3: a promoted corrupt file answered every new sortie with 422 while
/api/ready said ready). Since migration 0008 the bytes are in the database: the damage
here is done to the stored blob, as a failing disk or a stray UPDATE would."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sqlalchemy import update

from core.model.checkpoint import CheckpointMeta, checkpoint_bytes, load_checkpoint
from server.checkpoint_files import ActiveCheckpointProbe, CheckpointFileError, load_registered
from server.embedded import LiveServer, live_server
from storage.checkpoint_blobs import stored_bytes
from storage.checkpoints import active_checkpoint, promote, register_candidate, set_gate_report
from storage.models import CheckpointBlob
from tests.polling import wait_for

pytestmark = pytest.mark.timeout(120)

ADMIN_PASSWORD = "admin-pass-1"
NOVICE = Path(__file__).resolve().parents[2] / "core" / "model" / "novice" / "novice.pt"


def flip_16_bytes(raw: bytes) -> bytes:
    out = bytearray(raw)
    for i in range(16):
        out[len(out) // 2 + i] ^= 0xFF
    return bytes(out)


def truncate(raw: bytes) -> bytes:
    return raw[: len(raw) // 2]


DAMAGE: dict[str, Callable[[bytes], bytes]] = {"flipped": flip_16_bytes, "truncated": truncate}


def rewrite_blob(server: LiveServer, checkpoint_id: int, change: Callable[[bytes], bytes]) -> bytes:
    """Replace a stored checkpoint's bytes with ``change(bytes)``; returns the original."""
    with server.state.store.sessions() as s:
        original = stored_bytes(s, checkpoint_id)
        assert original is not None
        new = change(original)
        s.execute(
            update(CheckpointBlob)
            .where(CheckpointBlob.checkpoint_id == checkpoint_id)
            .values(data=new, size=len(new))
        )
        s.commit()
    return original


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    with live_server(tmp_path / "console", admin_password=ADMIN_PASSWORD) as live:
        yield live


def _admin(server: LiveServer) -> str:
    return server.login("admin", ADMIN_PASSWORD)


def _candidate(server: LiveServer, damage: Callable[[bytes], bytes] | None) -> int:
    """A retrained-looking candidate whose stored bytes were damaged after registration."""
    net, _ = load_checkpoint(NOVICE)
    data, sha = checkpoint_bytes(net, CheckpointMeta(method="SPAR-HA"))
    with server.state.store.sessions() as s:
        active = active_checkpoint(s)
        assert active is not None
        row = register_candidate(
            s, method="SPAR-HA", config={}, sha256=sha, data=data, parent_id=active.id
        )
        set_gate_report(s, row.id, {"passed": True, "failures": [], "checks": []})
        candidate_id = row.id
    if damage is not None:
        rewrite_blob(server, candidate_id, damage)
    return candidate_id


def _active_id(server: LiveServer) -> int:
    with server.state.store.sessions() as s:
        active = active_checkpoint(s)
        assert active is not None
        return active.id


def _new_sortie(server: LiveServer, token: str) -> int:
    with server.client(token) as c:
        r = c.post("/api/sorties", json={"preset": "easy", "river_seed": 3, "ic_seed": 1})
    return r.status_code


def test_the_shipped_novice_is_stored_in_the_database_not_the_data_dir(server, tmp_path):
    with server.state.store.sessions() as s:
        active = active_checkpoint(s)
        assert active is not None and active.path == ""
        assert stored_bytes(s, active.id) == NOVICE.read_bytes()
        assert load_registered(s, active).meta.sha256 == active.sha256
    assert not (tmp_path / "console" / "checkpoints").exists()


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_checkpoint_is_not_promoted_even_with_a_reason(server, damage):
    admin = _admin(server)
    before = _active_id(server)
    candidate = _candidate(server, DAMAGE[damage])
    with server.client(admin) as c:
        r = c.post(f"/api/checkpoints/{candidate}/promote", json={"reason": "looks fine to me"})
    assert r.status_code == 409, r.text
    detail = r.json()["detail"]
    assert detail.startswith(f"checkpoint {candidate}: ") and "not promoted" in detail
    assert "modified or truncated" in detail
    assert _active_id(server) == before
    assert _new_sortie(server, admin) == 201  # new sorties still start from the active one
    with server.client() as c:
        assert c.get("/api/ready").json()["ready"] is True


def test_a_rollback_to_a_damaged_checkpoint_is_refused(server):
    admin = _admin(server)
    novice = _active_id(server)
    candidate = _candidate(server, None)  # sound, for now
    with server.client(admin) as c:
        assert c.post(f"/api/checkpoints/{candidate}/promote", json={}).status_code == 200
        rewrite_blob(server, novice, truncate)
        r = c.post("/api/checkpoints/rollback", json={})
        assert r.status_code == 409 and "not rolled back to" in r.json()["detail"], r.text
        r = c.post("/api/checkpoints/rollback", json={"to": novice})
        assert r.status_code == 409 and "not rolled back to" in r.json()["detail"], r.text
    assert _active_id(server) == candidate


def test_a_sortie_on_a_damaged_checkpoint_is_refused_with_the_reason(server):
    admin = _admin(server)
    candidate = _candidate(server, flip_16_bytes)
    with server.client(admin) as c:
        r = c.post(
            "/api/sorties",
            json={"preset": "easy", "river_seed": 3, "ic_seed": 1, "checkpoint_id": candidate},
        )
    assert r.status_code == 409, r.text
    assert f"checkpoint {candidate}: " in r.json()["detail"]


def test_ready_says_not_ready_while_the_active_checkpoint_cannot_load(server):
    active_id = _active_id(server)
    with server.client() as c:
        ok = c.get("/api/ready")
        assert ok.status_code == 200 and ok.json()["checkpoint"] == "ok"
        original = rewrite_blob(server, active_id, truncate)
        broken = c.get("/api/ready")
        assert broken.status_code == 503, broken.text
        body = broken.json()
        assert body["ready"] is False and body["database"] == "ok"
        assert body["checkpoint"].startswith(f"error: checkpoint {active_id}: ")
        rewrite_blob(server, active_id, lambda _: original)  # repaired: ready again
        again = c.get("/api/ready")
        assert again.status_code == 200 and again.json()["ready"] is True


def test_the_probe_sees_a_same_size_corruption_once_its_verdict_is_old(server):
    """A flip keeps the blob's size: the probe's cached verdict stands until ``recheck_s``."""
    active_id = _active_id(server)
    probe = ActiveCheckpointProbe(recheck_s=0.0)
    with server.state.store.sessions() as s:
        row = active_checkpoint(s)
        assert row is not None and probe.problem(s, row) is None
    rewrite_blob(server, active_id, flip_16_bytes)
    with server.state.store.sessions() as s:
        row = active_checkpoint(s)
        assert row is not None
        problem = probe.problem(s, row)
        assert problem is not None and problem.startswith(f"checkpoint {active_id}: ")
        with pytest.raises(CheckpointFileError, match="modified or truncated"):
            load_registered(s, row)


def test_the_watcher_refuses_an_active_checkpoint_corrupted_in_the_store(server):
    """Made active behind the routes' back (no load check) with damaged bytes: the hot-swap
    refuses it with the reason and the live sortie keeps the weights it flies."""
    admin = _admin(server)
    novice = _active_id(server)
    assert _new_sortie(server, admin) == 201
    [run] = server.state.manager.live_runs()
    candidate = _candidate(server, flip_16_bytes)
    with server.state.store.sessions() as s:
        promote(s, candidate)
    server.state.checkpoint_watcher.poke()
    history = server.state.checkpoint_watcher.swapper.history
    wait_for(lambda: any(h.checkpoint_id == candidate for h in history), 30, "the watcher")
    [refused] = [h for h in history if h.checkpoint_id == candidate]
    assert refused.error is not None and "modified or truncated" in refused.error
    assert refused.offered == 0 and run.loop.policy.checkpoint_id == novice
