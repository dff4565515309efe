"""No shared disk (issue 20 §2): a `spar worker` process given only the database URL and a
data directory of its own retrains, its candidate goes into the database, and a server with
another data directory promotes it, loads it (sha256 checked) and hot-swaps it into a live
sortie. Nothing is written to either data directory's checkpoints."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.embedded import live_server
from server.worker.requests import queue_retrain
from storage.checkpoint_blobs import stored_bytes
from storage.checkpoints import active_checkpoint, get_checkpoint
from storage.jobs import get_job
from storage.models import JobStatus
from storage.users import set_password
from tests.polling import wait_for
from tests.server.worker.conftest import Store

REPO = Path(__file__).resolve().parents[3]
PASSWORD = "admin-pass-1"

pytestmark = pytest.mark.timeout(300)


def _checkpoint_files(root: Path) -> list[Path]:
    return sorted(root.rglob("*.pt")) if root.exists() else []


@pytest.mark.postgres
@pytest.mark.parametrize("backend", ["postgresql"], indirect=True)
def test_a_worker_with_its_own_data_dir_feeds_a_server_with_another(store: Store, world, tmp_path):
    worker_dir, server_dir = tmp_path / "worker-host", tmp_path / "server-host"
    with store.sessions() as s:
        set_password(s, user_id=world.admin.id, password=PASSWORD)
        job = queue_retrain(s, sortie_ids=store.trained, hyperparams={"epochs": 2})
    # Nothing of the test's environment leaks in: the URL and the directory are all it has.
    env = {k: v for k, v in os.environ.items() if not k.startswith("SPAR_")}
    env["PYTHONPATH"] = str(REPO)
    argv = [sys.executable, "-m", "server.cli.main", "worker", "--db", store.url]
    argv += ["--data-dir", str(worker_dir), "--name", "other-host", "--once"]
    argv += ["--gate-rivers", "1", "--gate-ics", "2"]
    proc = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, timeout=240)
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    with store.sessions() as s:
        done = get_job(s, job.id)
        assert done.status is JobStatus.SUCCEEDED and done.worker == "other-host", done.error
        assert done.result_checkpoint_id is not None
        candidate = get_checkpoint(s, done.result_checkpoint_id)
        assert candidate.path == "" and stored_bytes(s, candidate.id) is not None
        assert candidate.gate_report is not None  # gated on the bytes read from the store
        candidate_id, candidate_sha = candidate.id, candidate.sha256
    assert _checkpoint_files(worker_dir) == []

    with live_server(server_dir, database_url=store.url) as live:
        token = live.login(world.admin.username, PASSWORD)
        with live.client(token) as c:
            r = c.post(
                "/api/sorties",
                json={"preset": "easy", "river_seed": 3, "ic_seed": 1, "mode": "auto"},
            )
            assert r.status_code == 201, r.text
            r = c.post(
                f"/api/checkpoints/{candidate_id}/promote",
                json={"reason": "the test's two-episode gate decides nothing"},
            )
            assert r.status_code == 200, r.text
            swapper = live.state.checkpoint_watcher.swapper
            wait_for(
                lambda: any(h.checkpoint_id == candidate_id for h in swapper.history),
                30,
                "the watcher to deliver the promoted candidate",
            )
            [delivery] = [h for h in swapper.history if h.checkpoint_id == candidate_id]
            assert delivery.ok and delivery.offered == 1, delivery
            ready = c.get("/api/ready").json()
            assert ready["checkpoint"] == "ok", ready  # the probe loaded it, sha256 checked
        with live.state.store.sessions() as s:
            active = active_checkpoint(s)
            assert active is not None and (active.id, active.sha256) == (
                candidate_id,
                candidate_sha,
            )
    assert _checkpoint_files(server_dir) == []
