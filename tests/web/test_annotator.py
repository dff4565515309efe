"""An annotator opens a stored sortie by its address, scrubs it with the keyboard and
relabels one step; the original stays visible, and the dataset builder sees the change."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from storage.dataset import build_buffer
from storage.db import make_engine, make_sessionmaker
from storage.settings import StoreSettings
from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import shoot
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test

RELABEL_T = 4
RELABEL_ACTION = [1, 0, 1, 1]  # yaw left: the missed intervention


def flown_sortie(console: LiveConsole, n_steps: int) -> dict:
    """A sortie the scripted overseer flew for at least ``n_steps`` steps, then stopped."""
    sortie = create_sortie(console, "olga", river_seed=21, mode="auto", step_hz=20)
    assert console.call("olga", "POST", f"/api/sorties/{sortie['id']}/start").status_code == 200
    wait_for(
        lambda: (
            console.call("olga", "GET", f"/api/sorties/{sortie['id']}").json()["steps"] >= n_steps
        ),
        what=f"{n_steps} auto steps",
    )
    res = console.call("olga", "POST", f"/api/sorties/{sortie['id']}/stop")
    assert res.status_code in (200, 409), res.text  # 409: it ended by itself first
    return dict(console.call("olga", "GET", f"/api/sorties/{sortie['id']}").json())


def test_relabel_a_step_and_the_dataset_builder_sees_it(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = flown_sortie(console, RELABEL_T + 3)
    original = steps_of(console, "anna", sortie["id"])["items"][RELABEL_T]
    page = pages(
        "anna", next_path=f"/annotator.html%3Fsortie%3D{sortie['id']}%26t%3D{RELABEL_T - 1}"
    )
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t={RELABEL_T - 1}")
    page.keyboard.press("ArrowRight")
    page.wait_for_url(f"**/annotator.html?sortie={sortie['id']}&t={RELABEL_T}")
    expect(page.locator("#decision-facts")).to_contain_text("as recorded")
    expect(page.locator("#history li")).to_have_count(1)  # only the original so far

    page.check("#rl-intervened")
    for branch, choice in enumerate(RELABEL_ACTION):
        page.locator(f"#rl-action select[data-branch='{branch}']").select_option(str(choice))
    page.fill("#rl-label", "-1")
    page.fill("#rl-reason", "missed the left bend")
    page.click("#rl-save")
    history = page.locator("#history li")
    expect(history).to_have_count(2)
    expect(history.nth(1)).to_contain_text("rev 1")
    expect(history.nth(1)).to_contain_text("anna")
    expect(history.nth(1)).to_contain_text("missed the left bend")
    expect(history.nth(0)).to_contain_text("original")
    expect(page.locator("#decision-tag")).to_contain_text("relabelled")
    shoot(page, "annotator-relabelled")

    step = console.call("anna", "GET", f"/api/sorties/{sortie['id']}/steps/{RELABEL_T}").json()
    assert step["effective"]["intervened"] is True
    assert step["effective"]["human_action"] == RELABEL_ACTION
    assert step["intervened"] == original["intervened"]  # the record itself is untouched

    settings = StoreSettings.from_env(data_dir=console.data_dir)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            buffer = build_buffer(session, [sortie["id"]])
    finally:
        engine.dispose()
    relabelled = buffer.episodes[0][RELABEL_T]
    assert relabelled.relabelled is True
    assert relabelled.intervened is True
    assert relabelled.human_action == tuple(RELABEL_ACTION)
    assert relabelled.label == -1.0
    assert sum(s.relabelled for s in buffer.steps()) == 1


def fly_by_rest(console: LiveConsole, n_steps: int, overrides: dict[int, list[int]]) -> int:
    """A gate sortie that olga decides over REST: ``overrides`` at their t, else approved."""
    sortie = create_sortie(console, "olga", river_seed=22)
    assert console.call("olga", "POST", f"/api/sorties/{sortie['id']}/start").status_code == 200
    for t in range(n_steps):
        body = {"t": t, "action": overrides.get(t)}

        def decided(body: dict = body) -> bool:
            res = console.call("olga", "POST", f"/api/sorties/{sortie['id']}/decisions", json=body)
            return res.status_code == 200  # 409 until step t is open

        wait_for(decided, what=f"step {body['t']} to open and take the decision")
    console.call("olga", "POST", f"/api/sorties/{sortie['id']}/stop")
    return int(sortie["id"])


def test_scrub_with_keys_and_timeline_marks_interventions(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie_id = fly_by_rest(console, 12, {6: [1, 0, 1, 1], 9: [1, 2, 1, 1]})
    page = pages("anna")
    page.goto(f"/annotator.html?sortie={sortie_id}&t=0")
    where = page.locator("#f-where")
    expect(where).to_have_text(f"sortie {sortie_id} · t=0")
    page.keyboard.press("Shift+ArrowRight")
    expect(where).to_have_text(f"sortie {sortie_id} · t=10")
    page.keyboard.press("ArrowLeft")
    expect(where).to_have_text(f"sortie {sortie_id} · t=9")
    page.keyboard.press("Home")
    expect(where).to_have_text(f"sortie {sortie_id} · t=0")
    page.keyboard.press("End")
    expect(where).to_have_text(f"sortie {sortie_id} · t=11")
    page.keyboard.press("Home")
    page.keyboard.press("n")  # the next intervention
    expect(where).to_have_text(f"sortie {sortie_id} · t=6")
    expect(page.locator("#decision-tag")).to_contain_text("OVERRIDE")
    expect(page.locator("#decision-facts")).to_contain_text("override: yaw left")
    page.keyboard.press("n")
    expect(where).to_have_text(f"sortie {sortie_id} · t=9")
    page.keyboard.press("p")
    expect(where).to_have_text(f"sortie {sortie_id} · t=6")
    # The timeline marks exactly the two interventions.
    ticks = page.evaluate(
        "window.sparAnnotator.steps.filter((s) => (s.effective ?? s).intervened).map((s) => s.t)"
    )
    assert ticks == [6, 9]
    # The FPV and mask of the step come from /api/frames.
    step = console.call("anna", "GET", f"/api/sorties/{sortie_id}/steps/6").json()
    # The sortie is named: a frame lives on the server that recorded it (several servers).
    mask_src = f"/api/frames/{step['mask_frame']}?sortie={sortie_id}"
    expect(page.locator("#step-mask")).to_have_attribute("src", mask_src)
    page.wait_for_function(
        "document.getElementById('step-mask').complete"
        " && document.getElementById('step-mask').naturalWidth === 128"
    )


def test_the_sortie_list_filters_by_interventions(pages: OpenPage, console: LiveConsole) -> None:
    clean = fly_by_rest(console, 2, {})
    overridden = fly_by_rest(console, 2, {1: [1, 0, 1, 1]})
    page = pages("anna")
    page.goto("/annotator.html")
    page.select_option("#flt-interv", "false")
    page.click("#filters button[type=submit]")
    page.wait_for_url("**has_interventions=false**")
    expect(page.get_by_test_id(f"sortie-row-{clean}")).to_have_count(1)
    expect(page.get_by_test_id(f"sortie-row-{overridden}")).to_have_count(0)
    page.select_option("#flt-interv", "true")
    page.click("#filters button[type=submit]")
    page.wait_for_url("**has_interventions=true**")
    expect(page.get_by_test_id(f"sortie-row-{overridden}")).to_have_count(1)
    expect(page.get_by_test_id(f"sortie-row-{clean}")).to_have_count(0)
    expected = console.call("anna", "GET", "/api/sorties", params={"has_interventions": "true"})
    expect(page.locator("#sortie-table tbody tr")).to_have_count(len(expected.json()["items"]))
