"""Driving the console's pages as a person would: log in through the form, read what
the page shows, press keys and buttons. Screenshots land under runs/test-artifacts/web/
(git-ignored), one folder per test run."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from playwright.sync_api import Browser, Page, StorageState, ViewportSize, expect

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--headless",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT: ViewportSize = {"width": 1366, "height": 768}  # the console's design size
ARTIFACTS = Path(__file__).resolve().parents[2] / "runs" / "test-artifacts" / "web"
WAIT_MS = 15_000


def shoot(page: Page, name: str) -> Path:
    """Save a screenshot of what the page shows now (a test artefact, not committed)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', name)}.png"  # test ids hold '/'

    page.screenshot(path=str(path))
    return path


def assert_inside(page: Page, selector: str, container: str) -> None:
    """``selector`` is visible and lies wholly inside ``container``'s box: not clipped by
    an ``overflow: hidden`` parent (a counter cut off at the end of a bar)."""
    expect(page.locator(selector)).to_be_visible()
    inner = page.locator(selector).bounding_box()
    outer = page.locator(container).bounding_box()
    assert inner is not None and outer is not None
    assert inner["width"] > 0 and inner["x"] >= outer["x"] - 0.5, (inner, outer)
    assert inner["x"] + inner["width"] <= outer["x"] + outer["width"] + 0.5, (inner, outer)


def open_page(
    browser: Browser, base_url: str, errors: list[str], storage_state: StorageState | None = None
) -> Page:
    """A new browser context (its own cookies, or those of ``storage_state``) at the
    console's design size; uncaught script errors are appended to ``errors``."""
    context = browser.new_context(viewport=VIEWPORT, base_url=base_url, storage_state=storage_state)
    page = context.new_page()
    page.on("pageerror", lambda exc: errors.append(f"{page.url}: {exc}"))
    return page


HOME = {"overseer": "/overseer.html", "annotator": "/annotator.html", "admin": "/admin.html"}


def log_in(page: Page, username: str, password: str, *, next_path: str | None = None) -> None:
    """Fill the login form and wait until the page it leads to has loaded."""
    page.goto(f"/?next={next_path}" if next_path else "/")
    page.fill("#username", username)
    page.fill("#password", password)
    page.click("#login-form button[type=submit]")
    page.wait_for_url(re.compile(r".*/(overseer|annotator|admin)\.html.*"), timeout=WAIT_MS)
    expect(page.get_by_test_id("who")).to_have_text(username, timeout=WAIT_MS)


def resume_session(page: Page, username: str, path: str) -> None:
    """Open ``path`` in a context that already holds ``username``'s session cookies."""
    page.goto(path)
    expect(page.get_by_test_id("who")).to_have_text(username, timeout=WAIT_MS)


def fetch_status(page: Page, method: str, path: str, body: object | None = None) -> int:
    """The HTTP status of a call made from the page through web/js/api.js (cookie + CSRF)."""
    return int(
        page.evaluate(
            """async ([method, path, body]) => {
                const { api, ApiError } = await import('/js/api.js');
                try {
                    await api(path, { method, body: body ?? undefined });
                    return 200;
                } catch (err) {
                    if (err instanceof ApiError) return err.status;
                    throw err;
                }
            }""",
            [method, path, body],
        )
    )


# ---- the overseer's flight view


def wait_open_step(page: Page, t: int, timeout_ms: int = WAIT_MS) -> None:
    """Wait until the page offers step ``t`` for a decision (approve enabled)."""
    expect(page.locator("#proposal-what")).to_have_text(f"space flies t={t}:", timeout=timeout_ms)
    expect(page.locator("#approve")).to_be_enabled(timeout=timeout_ms)


def wait_executed(page: Page, t: int, timeout_ms: int = WAIT_MS) -> None:
    """Wait until the top bar reports step ``t`` as executed."""
    expect(page.locator("#f-last")).to_contain_text(f"t={t} ", timeout=timeout_ms)


def proposed_action(page: Page) -> list[int]:
    """The proposal the pad marks (one 'proposed' choice per branch)."""
    action = []
    for branch in range(4):
        marked = page.locator(f"#pad button.proposed[data-branch='{branch}']")
        expect(marked).to_have_count(1)
        action.append(int(marked.get_attribute("data-choice") or "-1"))
    return action


def override_with_pad(page: Page, action: Sequence[int]) -> None:
    """Compose ``action`` by clicking the pad's buttons, then click OVERRIDE."""
    for branch, choice in enumerate(action):
        page.get_by_test_id(f"pad-{branch}-{choice}").click()
    expect(page.locator("#composed")).to_contain_text("override:")
    page.click("#send-override")


def flight_state(page: Page) -> str:
    """The state word the top bar shows (RUNNING, HOLDING: reason, ...)."""
    return page.get_by_test_id("state").inner_text()
