"""Two `spar serve` and two `spar worker` processes on one PostgreSQL store (issue 20's
acceptance): in a real Chromium an overseer logs in on server A, opens a sortie that
server B flies and flies it through A (approvals by key, overrides with the pad); a
retrain of that sortie, run by whichever worker claims it and promoted on A, reaches a
sortie flying on B between two of its steps."""

from __future__ import annotations

import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, expect

from tests.polling import wait_for
from tests.server.served import PASSWORD, Served, spawn_worker
from tests.storage import conftest as store_fixtures
from tests.web.console_pages import (
    WAIT_MS,
    log_in,
    open_page,
    override_with_pad,
    proposed_action,
    shoot,
    wait_open_step,
)

pg_cluster = store_fixtures.pg_cluster
pg_template = store_fixtures.pg_template

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.timeout(420)]

OVERRIDES = {2: [1, 0, 1, 1], 4: [1, 2, 1, 1]}  # yaw left, yaw right
N_STEPS = 6


@pytest.fixture
def fleet(pg_cluster, pg_template, tmp_path: Path) -> Iterator[tuple[Served, Served]]:
    name = f"fleet_{uuid.uuid4().hex[:10]}"
    url = pg_cluster.create_database(name, template=pg_template)
    a = Served(url, tmp_path / "a")
    b: Served | None = None
    workers: list[subprocess.Popen[bytes]] = []
    try:
        a.wait_ready()  # first: it creates the admin and stores the novice
        b = Served(url, tmp_path / "b")
        b.wait_ready()
        workers = [spawn_worker(url, tmp_path / f"worker-{i}", f"w-{i}") for i in range(2)]
        yield a, b
    finally:
        for w in workers:
            w.kill()
            w.wait(timeout=30)
        if b is not None:
            b.stop()
        a.stop()
        pg_cluster.drop_database(name)


def _wait_job(on_a: httpx.Client, job_id: int) -> dict:
    def done() -> bool:
        return on_a.get(f"/api/jobs/{job_id}").json()["status"] in ("succeeded", "failed")

    wait_for(done, 300, "a worker to finish the retrain", interval_s=0.5)
    return on_a.get(f"/api/jobs/{job_id}").json()


def test_fly_through_a_a_sortie_b_flies_and_a_promotion_on_a_reaches_b(
    fleet: tuple[Served, Served], browser: Browser
) -> None:
    a, b = fleet
    with a.client() as on_a, b.client() as on_b:
        flown = on_b.post("/api/sorties", json={"preset": "medium", "mode": "gate"}).json()["id"]
        owner_b = on_b.get(f"/api/sorties/{flown}").json()["owner_server"]

        errors: list[str] = []
        page = open_page(browser, a.url, errors)
        log_in(page, "admin", PASSWORD, next_path=f"/overseer.html?sortie={flown}")
        page.goto(f"/overseer.html?sortie={flown}")
        expect(page.get_by_test_id("link")).to_have_text("link ok")
        expect(page.get_by_test_id("state")).to_have_text("READY")
        page.click("#btn-start")
        for t in range(N_STEPS):
            wait_open_step(page, t, timeout_ms=WAIT_MS * 2)
            if t in OVERRIDES:
                override_with_pad(page, OVERRIDES[t])
            else:
                proposed_action(page)
                page.keyboard.press("Space")
        wait_for(
            lambda: on_a.get(f"/api/sorties/{flown}/steps").json()["total"] >= N_STEPS,
            60,
            "the steps flown through A stored by B",
        )
        shoot(page, "two-servers-flown-through-a")
        assert on_a.post(f"/api/sorties/{flown}/stop").status_code == 200  # relayed to B
        wait_for(  # it ends after the step in progress; a job refuses a sortie still open
            lambda: on_a.get(f"/api/sorties/{flown}").json().get("state") == "ended",
            60,
            "the stopped sortie to end",
        )
        steps = on_a.get(f"/api/sorties/{flown}/steps").json()["items"]
        assert [s["t"] for s in steps if s["intervened"]] == sorted(OVERRIDES)
        assert errors == []

        # A sortie flying on B while the retrain runs and is promoted on A.
        live = on_b.post("/api/sorties", json={"preset": "medium", "mode": "auto"}).json()["id"]
        assert on_b.post(f"/api/sorties/{live}/start").status_code == 200
        job = on_a.post("/api/jobs", json={"sortie_ids": [flown]}).json()
        finished = _wait_job(on_a, job["id"])
        assert finished["status"] == "succeeded", finished.get("error")
        candidate = finished["result_checkpoint_id"]
        promoted = on_a.post(
            f"/api/checkpoints/{candidate}/promote", json={"reason": "two-server test"}
        )
        assert promoted.status_code == 200, promoted.text

        def swapped() -> bool:
            seen = on_a.get(f"/api/sorties/{live}")  # relayed to B, the owner
            return seen.headers.get("x-spar-served-by") == owner_b and (
                seen.json()["checkpoint_id"] == candidate
            )

        wait_for(swapped, 60, "the promotion on A to reach the sortie on B")
        on_b.post(f"/api/sorties/{live}/stop")
