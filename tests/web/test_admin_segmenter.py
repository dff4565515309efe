"""The admin page's water-segmenter form: a value out of range is refused with the
server's reason and changes nothing; a valid change is saved (the API and the form agree,
and it is kept in the data directory); reset goes back to the environment's values."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from core.perception.water_segmenter import WaterSegmenterParams
from tests.web.conftest import OpenPage
from tests.web.console_pages import shoot
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test


def test_tune_the_water_segmenter_from_the_admin_page(
    pages: OpenPage, console: LiveConsole
) -> None:
    page = pages("admin")
    form = page.locator("#seg-form")
    form.scroll_into_view_if_needed()
    expect(page.locator("#seg-table tbody tr")).to_have_count(9)
    expect(page.locator("#seg-hue_min")).to_have_value("86")
    expect(page.locator("#seg-source")).to_contain_text("from the environment")
    expect(page.locator("#seg-save")).to_be_disabled()  # nothing changed yet

    page.fill("#seg-hue_min", "500")
    expect(page.locator("#seg-save")).to_have_text("Save 1 change")
    page.click("#seg-save")
    expect(page.locator("#seg-status")).to_have_text(
        "refused: hue_min must be within [0, 179], got 500"
    )
    assert console.call("admin", "GET", "/api/segmenter").json()["params"]["hue_min"] == 86

    page.fill("#seg-hue_min", "80")
    page.fill("#seg-texture_max", "32.5")
    page.click("#seg-save")
    expect(page.locator("#seg-status")).to_contain_text("saved: hue_min 80, texture_max 32.5")
    expect(page.locator("#seg-source")).to_contain_text("set here")
    expect(page.locator("#seg-hue_min-help")).to_contain_text("environment: 86")
    answer = console.call("admin", "GET", "/api/segmenter").json()
    assert answer["params"]["hue_min"] == 80 and answer["params"]["texture_max"] == 32.5
    assert (console.data_dir / "segmenter.json").exists()
    # Legible at the console's design size: the section fits the width, text not tiny.
    assert page.evaluate("document.documentElement.scrollWidth") <= 1366
    box = form.bounding_box()
    assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= 1366
    size = page.evaluate(
        "parseFloat(getComputedStyle(document.querySelector('#seg-table td')).fontSize)"
    )
    assert size >= 13
    shoot(page, "admin-segmenter-saved")

    page.click("#seg-reset")
    expect(page.locator("#seg-status")).to_have_text("back to the environment's values")
    expect(page.locator("#seg-hue_min")).to_have_value("86")
    params = console.call("admin", "GET", "/api/segmenter").json()["params"]
    assert params == WaterSegmenterParams().as_dict()
