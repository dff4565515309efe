"""A corrupt checkpoint file is never made active, and readiness says when the active one
cannot load (the issue's D3: a promoted corrupt file answered every new sortie with 422
while /api/ready said ready)."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from core.model.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
from server.embedded import LiveServer, live_server
from storage.checkpoints import (
    active_checkpoint,
    get_checkpoint,
    register_candidate,
    set_gate_report,
)

pytestmark = pytest.mark.timeout(120)

ADMIN_PASSWORD = "admin-pass-1"
NOVICE = Path(__file__).resolve().parents[2] / "core" / "model" / "novice" / "novice.pt"


def flip_16_bytes(path: Path) -> None:
    raw = bytearray(path.read_bytes())
    for i in range(16):
        raw[len(raw) // 2 + i] ^= 0xFF
    path.write_bytes(bytes(raw))


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


DAMAGE: dict[str, Callable[[Path], None]] = {"flipped": flip_16_bytes, "truncated": truncate}


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    with live_server(tmp_path / "console", admin_password=ADMIN_PASSWORD) as live:
        yield live


def _admin(server: LiveServer) -> str:
    return server.login("admin", ADMIN_PASSWORD)


def _candidate(server: LiveServer, tmp_path: Path, damage: Callable[[Path], None]) -> int:
    """A retrained-looking candidate whose file was damaged after it was registered."""
    net, _ = load_checkpoint(NOVICE)
    path = tmp_path / "candidate.pt"
    sha = save_checkpoint(path, net, CheckpointMeta(method="SPAR-HA"))
    with server.state.store.sessions() as s:
        active = active_checkpoint(s)
        assert active is not None
        row = register_candidate(
            s, method="SPAR-HA", config={}, sha256=sha, path=str(path), parent_id=active.id
        )
        set_gate_report(s, row.id, {"passed": True, "failures": [], "checks": []})
        candidate_id = row.id
    damage(path)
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


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_file_is_not_promoted_even_with_a_reason(server, tmp_path, damage):
    admin = _admin(server)
    before = _active_id(server)
    candidate = _candidate(server, tmp_path, DAMAGE[damage])
    with server.client(admin) as c:
        r = c.post(f"/api/checkpoints/{candidate}/promote", json={"reason": "looks fine to me"})
    assert r.status_code == 409, r.text
    detail = r.json()["detail"]
    assert detail.startswith(f"checkpoint {candidate}: ") and "not promoted" in detail
    assert _active_id(server) == before
    assert _new_sortie(server, admin) == 201  # new sorties still start from the active one
    with server.client() as c:
        assert c.get("/api/ready").json()["ready"] is True


def test_a_rollback_to_a_damaged_file_is_refused(server, tmp_path):
    admin = _admin(server)
    novice = _active_id(server)
    candidate = _candidate(server, tmp_path, lambda p: None)  # sound, for now
    with server.client(admin) as c:
        assert c.post(f"/api/checkpoints/{candidate}/promote", json={}).status_code == 200
        with server.state.store.sessions() as s:
            novice_path = Path(get_checkpoint(s, novice).path)
        truncate(novice_path)
        r = c.post("/api/checkpoints/rollback", json={})
        assert r.status_code == 409 and "not rolled back to" in r.json()["detail"], r.text
        r = c.post("/api/checkpoints/rollback", json={"to": novice})
        assert r.status_code == 409 and "not rolled back to" in r.json()["detail"], r.text
    assert _active_id(server) == candidate


def test_ready_says_not_ready_while_the_active_file_cannot_load(server, tmp_path):
    with server.state.store.sessions() as s:
        active = active_checkpoint(s)
        assert active is not None
        path, active_id = Path(active.path), active.id
    with server.client() as c:
        ok = c.get("/api/ready")
        assert ok.status_code == 200 and ok.json()["checkpoint"] == "ok"
        backup = tmp_path / "backup.pt"
        shutil.copyfile(path, backup)
        flip_16_bytes(path)
        broken = c.get("/api/ready")
        assert broken.status_code == 503, broken.text
        body = broken.json()
        assert body["ready"] is False and body["database"] == "ok"
        assert body["checkpoint"].startswith(f"error: checkpoint {active_id}: ")
        shutil.copyfile(backup, path)  # repaired: ready again
        again = c.get("/api/ready")
        assert again.status_code == 200 and again.json()["ready"] is True
