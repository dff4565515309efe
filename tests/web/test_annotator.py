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


def test_scrub_with_keys_and_timeline_marks_interventions(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = flown_sortie(console, 12)
    page = pages("anna")
    page.goto(f"/annotator.html?sortie={sortie['id']}&t=0")
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t=0")
    page.keyboard.press("Shift+ArrowRight")
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t=10")
    page.keyboard.press("ArrowLeft")
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t=9")
    page.keyboard.press("Home")
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t=0")
    steps = steps_of(console, "anna", sortie["id"])["items"]
    last_t = steps[-1]["t"]
    page.keyboard.press("End")
    expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t={last_t}")
    first_override = next((s["t"] for s in steps if s["intervened"]), None)
    if first_override is not None:
        page.keyboard.press("Home")
        page.keyboard.press("n")
        expect(page.locator("#f-where")).to_have_text(f"sortie {sortie['id']} · t={first_override}")
        expect(page.locator("#decision-tag")).to_contain_text("OVERRIDE")
    # The FPV and mask of the step come from /api/frames.
    expect(page.locator("#step-mask")).to_have_attribute(
        "src", f"/api/frames/{steps[-1]['mask_frame']}"
    )
    loaded = page.evaluate("document.getElementById('step-mask').naturalWidth")
    assert loaded == 128


def test_the_sortie_list_filters_by_interventions(pages: OpenPage, console: LiveConsole) -> None:
    flown_sortie(console, 3)
    page = pages("anna")
    page.goto("/annotator.html")
    page.select_option("#flt-interv", "false")
    page.click("#filters button[type=submit]")
    page.wait_for_url("**has_interventions=false**")
    expected = console.call(
        "anna", "GET", "/api/sorties", params={"has_interventions": "false", "limit": 50}
    ).json()
    rows = page.locator("#sortie-table tbody tr")
    expect(rows).to_have_count(len(expected["items"]))
    for item in expected["items"]:
        assert item["interventions"] == 0
