"""Queries in the browser: a gate sortie with a query budget shows DEMONSTRATE on a queried
step with its proposal hidden; the overseer answers by key (and skips one with "can't
tell"); the store holds the query (rule, score, probability, answer); a retrain from that
sortie, run by the worker's job path, counts the demonstration in its buffer."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from playwright.sync_api import Page, expect

from server.worker import Worker, WorkerSettings
from storage.checkpoints import get_checkpoint
from storage.dataset import build_buffer
from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import assert_inside, override_with_pad, shoot, wait_executed
from tests.web.live_console import LiveConsole
from tests.web.test_retrain_loop import WEB_GATE, keep_active  # noqa: F401  (a fixture)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

UP = [0, 1, 1, 1]
YAW_LEFT = [1, 0, 1, 1]
QUERIES = {"rule": "Q1", "label_budget": 20, "min_gap": 2}  # one ask in every 4 steps
MAX_STEPS = 24


@pytest.fixture
def worker(console: LiveConsole) -> Iterator[Worker]:
    store = console.state.store
    settings = WorkerSettings(name="w-queries", poll_s=0.05, gate=WEB_GATE, min_interventions=1)
    running = Worker(store.engine, store.data_dir, settings)
    thread = threading.Thread(target=running.run, name="w-queries", daemon=True)
    thread.start()
    yield running
    running.stop()
    thread.join(timeout=60)
    assert not thread.is_alive(), "the worker did not stop"


def open_kind(page: Page, t: int) -> str:
    """Wait until step ``t`` is offered: "query" (DEMONSTRATE) or "proposal"."""

    def offered() -> str | None:
        kind = page.evaluate(
            """(t) => {
              const v = window.sparFlight;
              if (v?.query && v.query.t === t) return "query";
              if (v?.proposal && v.proposal.t === t) return "proposal";
              return null;
            }""",
            t,
        )
        return str(kind) if kind else None

    return wait_for(offered, what=f"step {t} offered")


def test_demonstrate_by_key_is_stored_and_a_retrain_counts_it(
    pages: OpenPage,
    console: LiveConsole,
    worker: Worker,
    keep_active: int,  # noqa: F811
) -> None:
    sortie = create_sortie(console, "olga", river_seed=11, decision_timeout_s=600, queries=QUERIES)
    sid = sortie["id"]
    assert sortie["queries"] == QUERIES
    page = pages("olga", next_path=f"/overseer.html?sortie={sid}")
    page.goto(f"/overseer.html?sortie={sid}")
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    expect(page.get_by_test_id("labels")).to_have_text("labels 0/20")
    page.click("#btn-start")
    answered = skipped = overridden = None
    t = 0
    while t < MAX_STEPS and None in (answered, skipped, overridden):
        kind = open_kind(page, t)
        if kind == "query":
            box = page.locator("#demonstrate")
            expect(box).to_be_visible()
            expect(page.locator("#demonstrate-t")).to_have_text(f"t={t}")
            # The proposal and its probabilities are hidden until the answer is sent.
            expect(page.locator("#headline")).to_be_hidden()
            expect(page.locator("#pad")).to_be_hidden()
            expect(page.locator("#motions button")).to_have_count(8)
            if answered is None:
                shoot(page, "queries-demonstrate")
                page.keyboard.press("Space")  # approves nothing unseen: still asking
                expect(box).to_be_visible()
                page.keyboard.press("w")  # up
                answered = t
                wait_executed(page, t)
            else:
                page.keyboard.press("x")  # can't tell: the step is then decided as usual
                # Waits for the server's answer to reach the page (the proposal shown), then
                # checks it is the same step, now offered as an ordinary proposal.
                expect(page.locator("#headline")).to_be_visible()
                assert open_kind(page, t) == "proposal"
                page.keyboard.press("Space")
                skipped = t
                wait_executed(page, t)
        elif answered is not None and overridden is None:
            override_with_pad(page, YAW_LEFT)
            overridden = t
            wait_executed(page, t)
        else:
            page.keyboard.press("Space")
            wait_executed(page, t)
        t += 1
    assert None not in (answered, skipped, overridden), (answered, skipped, overridden)
    expect(page.get_by_test_id("labels")).to_have_text("labels 2/20")  # answer + override
    # The counter is whole on screen beside every other fact of a flying sortie (it was cut
    # off at the bar's end once the checkpoint and vehicle facts were long).
    assert_inside(page, "#f-labels", "#facts")
    console.call("olga", "POST", f"/api/sorties/{sid}/stop")

    steps = {s["t"]: s for s in steps_of(console, "admin", sid)["items"]}
    asked = [s for s in steps.values() if s["query"] is not None]
    assert {s["t"] for s in asked} >= {answered, skipped}
    q = steps[answered]["query"]
    assert q["rule"] == "Q1" and q["answer"] == "demonstrated"
    assert q["probability"] == pytest.approx(0.25) and isinstance(q["score"], float)
    assert q["latency_ms"] is not None and steps[answered]["decided_by"] == "olga"
    assert steps[answered]["executed_action"] == UP and not steps[answered]["intervened"]
    assert steps[skipped]["query"]["answer"] == "skipped"
    # The annotator finds the queries (q jumps to the next one) and sees what was asked.
    annotator = pages("anna", next_path=f"/annotator.html?sortie={sid}&t=0")
    annotator.goto(f"/annotator.html?sortie={sid}&t=0")
    expect(annotator.locator("#decision-facts")).to_contain_text("t")
    annotator.keyboard.press("q")
    first = min(s["t"] for s in asked)
    annotator.wait_for_url(f"**/annotator.html?sortie={sid}&t={first}")
    expect(annotator.locator("#decision-facts")).to_contain_text("Q1 · score")
    store = console.state.store
    with store.sessions() as s:
        buffer = build_buffer(s, [sid])
    assert buffer.n_demonstrations == 1 and buffer.n_interventions == 1

    body = {"sortie_ids": [sid], "hyperparams": {"epochs": 2, "steps_per_epoch": 3}}
    res = console.call("admin", "POST", "/api/jobs", json=body)
    assert res.status_code == 201, res.text
    job_id = res.json()["id"]
    job = wait_for(
        lambda: (
            j
            if (j := console.call("admin", "GET", f"/api/jobs/{job_id}").json())["status"]
            in ("succeeded", "failed")
            else None
        ),
        timeout_s=150,
        what=f"job {job_id} to finish",
    )
    assert job["status"] == "succeeded", job
    with store.sessions() as s:
        metrics = get_checkpoint(s, job["result_checkpoint_id"]).metrics or {}
    # The retrain's own stats: its buffer held the answered query as a label.
    assert metrics["n_demonstrations"] >= 1 and metrics["n_interventions"] >= 1, metrics


def test_the_admin_sets_the_query_defaults_and_the_create_form_starts_from_them(
    pages: OpenPage, console: LiveConsole
) -> None:
    admin = pages("admin", next_path="/admin.html")
    admin.goto("/admin.html")
    try:
        admin.select_option("#qd-rule", "Q2")
        admin.fill("#qd-budget", "-3")
        admin.click("#qd-save")
        expect(admin.locator("#qd-status")).to_contain_text("refused")
        admin.fill("#qd-budget", "9")
        admin.fill("#qd-gap", "4")
        admin.click("#qd-save")
        expect(admin.locator("#qd-status")).to_contain_text("saved: Q2, budget 9, gap 4")
        got = console.call("admin", "GET", "/api/queries/defaults").json()
        assert (got["rule"], got["label_budget"], got["min_gap"]) == ("Q2", 9, 4)
        overseer = pages("olga", next_path="/overseer.html")
        overseer.goto("/overseer.html")
        expect(overseer.locator("#c-rule")).to_have_value("Q2")
        expect(overseer.locator("#c-budget")).to_have_value("9")
        expect(overseer.locator("#c-gap")).to_have_value("4")
    finally:
        body = {"rule": "off", "label_budget": 150, "min_gap": 5}
        assert console.call("admin", "PUT", "/api/queries/defaults", json=body).status_code == 200
