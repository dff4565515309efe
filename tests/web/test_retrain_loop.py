"""The whole loop in the browser: an overseer overrides some steps of a gate-mode sortie,
an admin retrains on them from the admin page, a worker runs the job, the candidate
passes the gate, the admin promotes it, and the still-running sortie's next proposal
comes from it (the overseer page names the new checkpoint and announces the change);
the store agrees step by step. A second test promotes past a failed gate, which the page
allows only with a written, audited reason."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from dataclasses import replace

import pytest
from playwright.sync_api import expect

from core.learn.gate_settings import GateSettings
from core.model.checkpoint import save_checkpoint
from server.checkpoint_files import load_registered
from server.worker import Worker, WorkerSettings
from storage.checkpoints import get_checkpoint, register_candidate, set_gate_report
from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import override_with_pad, shoot, wait_executed, wait_open_step
from tests.web.live_console import LiveConsole

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

OVERRIDES = {1: [1, 0, 1, 1], 3: [1, 2, 1, 1], 5: [1, 1, 1, 0]}  # yaw left, yaw right, lat. left
FLOWN = 7  # steps 0..6 decided before the retrain; step 7 stays open meanwhile
# The gate's real code path on one IC and no floor, so the simulated checks cannot fail
# (one pair is no evidence; this test is about the loop, not about how much three
# overrides teach): the verdict is still computed from the structural checks and the
# flights, and shown as computed. The worker's intervention floor is lowered to match.
WEB_GATE = GateSettings(n_rivers=1, ics_per_river=1, shadow_sorties=2, relative_floor=0.0)


@pytest.fixture
def worker(console: LiveConsole) -> Iterator[Worker]:
    """`spar worker`'s loop in a thread of the test process, against the console's store."""
    store = console.state.store
    settings = WorkerSettings(name="w-web", poll_s=0.05, gate=WEB_GATE, min_interventions=1)
    running = Worker(store.engine, store.data_dir, settings)
    thread = threading.Thread(target=running.run, name="w-web", daemon=True)
    thread.start()
    yield running
    running.stop()
    thread.join(timeout=60)
    assert not thread.is_alive(), "the worker did not stop"


@pytest.fixture
def keep_active(console: LiveConsole) -> Iterator[int]:
    """The active checkpoint's id; active again after the test (the console is shared by
    the whole session, and other tests expect the shipped one)."""
    before = int(console.call("admin", "GET", "/api/checkpoints/active").json()["id"])
    yield before
    now = console.call("admin", "GET", "/api/checkpoints/active").json()["id"]
    if now != before:
        back = console.call("admin", "POST", "/api/checkpoints/rollback", json={"to": before})
        assert back.status_code == 200, back.text


def test_override_retrain_promote_and_the_running_sortie_flies_the_new_weights(
    pages: OpenPage, console: LiveConsole, worker: Worker, keep_active: int
) -> None:
    old = console.call("admin", "GET", "/api/checkpoints/active").json()
    sortie = create_sortie(console, "olga", river_seed=11, decision_timeout_s=600)
    sid = sortie["id"]
    overseer = pages("olga", next_path=f"/overseer.html?sortie={sid}")
    overseer.goto(f"/overseer.html?sortie={sid}")
    expect(overseer.get_by_test_id("link")).to_have_text("link ok")
    overseer.click("#btn-start")
    for t in range(FLOWN):
        wait_open_step(overseer, t)
        if t in OVERRIDES:
            override_with_pad(overseer, OVERRIDES[t])
        else:
            overseer.keyboard.press("Space")
        wait_executed(overseer, t)
    wait_open_step(overseer, FLOWN)
    expect(overseer.locator("#f-ckpt")).to_contain_text(f"ckpt {old['id']}")

    admin = pages("admin")
    admin.fill("#nj-sorties", str(sid))
    admin.fill("#nj-hyper", json.dumps({"epochs": 3, "steps_per_epoch": 5}))
    admin.click("#job-form button[type=submit]")
    job = wait_for(
        lambda: next(
            (
                j
                for j in console.call("admin", "GET", "/api/jobs").json()
                if j["sortie_ids"] == [sid]
            ),
            None,
        ),
        what="the queued job",
    )
    row = admin.locator(f"#jobs-table tbody tr[data-id='{job['id']}']")
    expect(row).to_contain_text("succeeded", timeout=60_000)
    expect(row).to_contain_text("gate passed")
    expect(row.locator("progress")).to_have_attribute("value", "100")
    # The loss curve followed the job: one point per epoch of its three.
    expect(admin.locator("#job-curve-title")).to_contain_text(f"job {job['id']}")
    expect(admin.locator("#job-curve path.line.loss")).to_have_count(1)
    label = admin.locator("#job-curve svg").get_attribute("aria-label") or ""
    assert label.startswith("loss per epoch, last epoch 3 of 3: loss "), label
    admin.locator("#job-curve").scroll_into_view_if_needed()
    shoot(admin, "retrain-loop-job-done")
    job = console.call("admin", "GET", f"/api/jobs/{job['id']}").json()
    cand = job["result_checkpoint_id"]
    assert job["status"] == "succeeded" and job["detail"]["gate_passed"] is True, job

    # The lineage tree holds the candidate under the active checkpoint; its report shows.
    node = admin.get_by_test_id(f"lineage-{cand}")
    expect(node).to_contain_text("gate passed")
    parent_item = admin.locator("#lineage li", has=admin.get_by_test_id(f"lineage-{old['id']}"))
    expect(parent_item.first.get_by_test_id(f"lineage-{cand}")).to_have_count(1)
    node.click()
    report = admin.locator("#gate-report")
    expect(report.get_by_test_id("gate-verdict")).to_have_text("gate passed")
    for check in (
        "losses_finite",
        "weights_finite",
        "hash",
        "architecture",
        "simulated_reward",
        "simulated_coverage",
        "simulated_safety",
    ):
        expect(report.get_by_test_id("gate-checks")).to_contain_text(check)
    expect(report.get_by_test_id("gate-simulated")).to_contain_text("mean coverage")
    expect(report.get_by_test_id("gate-verdict-basis")).to_contain_text(
        "1 of 1 flown, passed at look 1 of 3"
    )
    expect(report.get_by_test_id("gate-verdict-basis")).to_contain_text(
        "Power to fail a 20 % reward drop"
    )
    expect(report.get_by_test_id("gate-simulated")).to_contain_text(f"reference (ckpt {old['id']})")
    shoot(admin, "retrain-loop-gate-report")
    admin.click("#promote-selected")
    expect(admin.locator("#f-where")).to_have_text(f"checkpoint {cand} is active")
    expect(admin.get_by_test_id(f"lineage-{cand}")).to_contain_text("ACTIVE")
    assert console.call("admin", "GET", "/api/checkpoints/active").json()["id"] == cand

    # The open step was proposed by the old weights; the next one comes from the new, once
    # the server has loaded them (in the background, while the step stays open).
    swapper = console.state.checkpoint_watcher.swapper
    wait_for(
        lambda: cand in [r.checkpoint_id for r in swapper.history if r.ok],
        what=f"checkpoint {cand} delivered to the live sorties",
    )
    overseer.keyboard.press("Space")
    wait_executed(overseer, FLOWN)
    wait_open_step(overseer, FLOWN + 1)
    expect(overseer.locator("#f-ckpt")).to_contain_text(f"ckpt {cand}")
    expect(overseer.get_by_test_id("ckpt-notice")).to_contain_text(
        f"NEW since t={FLOWN + 1} (was ckpt {old['id']})"
    )
    shoot(overseer, "retrain-loop-overseer-after-swap")
    overseer.keyboard.press("Space")
    wait_executed(overseer, FLOWN + 1)
    console.call("olga", "POST", f"/api/sorties/{sid}/stop")

    steps = steps_of(console, "admin", sid)
    ts = [s["t"] for s in steps["items"]]
    assert steps["total"] == FLOWN + 2 and ts == list(range(FLOWN + 2)), ts  # none lost or doubled
    assert [s["checkpoint_id"] for s in steps["items"]] == [old["id"]] * (FLOWN + 1) + [cand]
    assert {s["t"] for s in steps["items"] if s["intervened"]} == set(OVERRIDES)

    # The rate chart counts this sortie from its stored steps: 3 overrides in 9 reviewed.
    admin.reload()
    bar = admin.locator(f"#rate-chart g.bar[data-key='s{sid}']")
    expect(bar.locator("title")).to_contain_text(
        f"sortie {sid}: 3 interventions in {FLOWN + 2} reviewed steps"
    )
    expect(bar).to_contain_text("33 %")
    expect(admin.locator(f"#rate-chart g.bar.marked[data-key='c{cand}']")).to_have_count(1)
    admin.locator("#rate-chart").scroll_into_view_if_needed()
    shoot(admin, "retrain-loop-rates")


def test_promoting_past_a_failed_gate_needs_a_written_reason(
    pages: OpenPage, console: LiveConsole, keep_active: int
) -> None:
    active = console.call("admin", "GET", "/api/checkpoints/active").json()
    store = console.state.store
    failures = [
        "simulated_reward: mean reward 1.00 vs reference 9.00 over 64 paired episodes, look 1"
        " of 3: paired t one-sided p(worse) = 1e-09 < 0.001; floor 0.8 x reference = 7.20"
        " (checked at the last look)"
    ]
    with store.sessions() as s:
        net, meta = load_registered(s, get_checkpoint(s, active["id"]))
    # A real file of its own (its own sha256): the parent's weights, said to be SPAR-H's.
    path = store.data_dir / "checkpoints" / "failed-gate.pt"
    path.parent.mkdir(parents=True, exist_ok=True)
    sha = save_checkpoint(path, net, replace(meta, method="SPAR-H", parent_sha256=meta.sha256))
    with store.sessions() as s:
        row = register_candidate(
            s, method="SPAR-H", config={}, sha256=sha, path=str(path), parent_id=active["id"]
        )
        set_gate_report(s, row.id, _failed_report(active["id"], failures))
        failed_id = row.id
    page = pages("admin")
    page.get_by_test_id(f"lineage-{failed_id}").click()
    report = page.locator("#gate-report")
    expect(report.get_by_test_id("gate-verdict")).to_have_text("gate FAILED")
    expect(report.get_by_test_id("gate-failures")).to_contain_text(failures[0])
    expect(report.get_by_test_id("gate-verdict-basis")).to_contain_text(
        "64 of 192 flown, failed at look 1 of 3"
    )
    expect(report.get_by_test_id("gate-verdict-basis")).to_contain_text(
        "Power to fail a 20 % reward drop: 88 % (false failures 5 %)"
    )
    expect(report.get_by_test_id("gate-shadow")).to_contain_text("agrees with approved proposals")
    expect(report.get_by_test_id("gate-shadow")).to_contain_text("50 % of 4")
    expect(page.locator("#promote-selected")).to_have_count(0)
    button = page.locator("#promote-override")
    expect(button).to_be_disabled()
    page.fill("#promote-reason", "   ")
    expect(button).to_be_disabled()  # blanks are no reason
    page.fill("#promote-reason", "flown by hand on river 3, fine")
    expect(button).to_be_enabled()
    shoot(page, "promote-past-failed-gate")
    button.click()
    expect(page.locator("#f-where")).to_have_text(f"checkpoint {failed_id} is active")
    assert console.call("admin", "GET", "/api/checkpoints/active").json()["id"] == failed_id
    audit = console.call("admin", "GET", "/api/audit", params={"limit": 20}).json()
    override = next(a for a in audit if a["action"] == "checkpoint.promote_override")
    assert override["detail"]["reason"] == "flown by hand on river 3, fine"


def _failed_report(reference_id: int, failures: list[str]) -> dict[str, object]:
    """A gate report as run_gate writes it, with a failed simulated check."""
    ok = [
        {"name": n, "passed": True, "detail": "ok"}
        for n in ("losses_finite", "weights_finite", "hash", "architecture")
    ]
    settings = replace(WEB_GATE, n_rivers=16, ics_per_river=12).to_dict()
    summary = {"mean_steps": 40.0, "end_reasons": {"Collision": 64}, "safety_violations": 64}
    detail = failures[0].removeprefix("simulated_reward: ")
    return {
        "passed": False,
        "decisive": False,
        "failures": failures,
        "checks": [*ok, {"name": "simulated_reward", "passed": False, "detail": detail}],
        "settings": {**settings, "reference_checkpoint_id": reference_id},
        "simulated": {
            "episodes": 64,
            "episodes_planned": 192,
            "stopped_at_look": 1,
            "decision": "fail",
            "decisive": False,
            "alpha": 0.05,
            "interim_alpha": 0.001,
            "relative_floor": 0.8,
            "candidate": {"mean_coverage": 0.02, "mean_reward": 1.0, **summary},
            "active": {"mean_coverage": 0.3, "mean_reward": 9.0, **summary},
            "floors": {"reward": 7.2, "coverage": 0.24},
            "power": {"drop": 0.2, "power": 0.88, "false_failure": 0.05},
        },
        "shadow": {
            "sortie_ids": [1],
            "candidate": _shadow(agree_intervened=1.0, agree_approved=0.5),
            "active": _shadow(agree_intervened=0.0, agree_approved=1.0),
        },
    }


def _shadow(*, agree_intervened: float, agree_approved: float) -> dict[str, object]:
    return {
        "intervened_steps": 2,
        "agree_intervened": agree_intervened,
        "approved_steps": 4,
        "agree_approved": agree_approved,
    }


def test_online_mode_is_switched_per_live_sortie_from_the_admin_page(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = create_sortie(console, "olga", river_seed=13, decision_timeout_s=600)
    sid = sortie["id"]
    assert console.call("olga", "POST", f"/api/sorties/{sid}/start").status_code == 200
    page = pages("admin")
    state = page.get_by_test_id(f"online-state-{sid}")
    expect(state).to_have_text("off")
    page.get_by_test_id(f"online-every-{sid}").fill("0")
    page.get_by_test_id(f"online-toggle-{sid}").click()
    expect(page.locator("#error-bar")).to_contain_text("N is a whole number of steps")
    assert console.call("admin", "GET", f"/api/sorties/{sid}/online").json()["enabled"] is False
    page.get_by_test_id(f"online-every-{sid}").fill("3")
    page.get_by_test_id(f"online-toggle-{sid}").click()
    expect(state).to_have_text("ON every 3")
    online = console.call("admin", "GET", f"/api/sorties/{sid}/online").json()
    assert online == {"sortie_id": sid, "enabled": True, "every": 3, "jobs": []}
    page.locator("#online-table").scroll_into_view_if_needed()
    shoot(page, "online-mode-on")
    page.get_by_test_id(f"online-toggle-{sid}").click()
    expect(state).to_have_text("off")
    assert console.call("admin", "GET", f"/api/sorties/{sid}/online").json()["enabled"] is False
    console.call("olga", "POST", f"/api/sorties/{sid}/stop")
    page.reload()
    expect(page.locator(f"#online-table tbody tr[data-id='{sid}']")).to_have_count(0)
