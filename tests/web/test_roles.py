"""Each role is refused where it does not belong: the page says so, and the server
answers 401 / 403 to the same calls made from the page (cookie + CSRF header)."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.web.conftest import OpenPage, create_sortie
from tests.web.console_pages import fetch_status
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test

PAGES_REFUSED = [
    ("anna", "/overseer.html"),
    ("anna", "/admin.html"),
    ("olga", "/admin.html"),
]


@pytest.mark.parametrize(("username", "path"), PAGES_REFUSED)
def test_a_page_refuses_a_role_that_does_not_belong(
    pages: OpenPage, username: str, path: str
) -> None:
    page = pages(username)
    page.goto(path)
    refusal = page.get_by_test_id("refused")
    expect(refusal).to_be_visible()
    expect(refusal).to_contain_text(f"You are logged in as {username}")


def test_the_admin_may_open_every_page(pages: OpenPage) -> None:
    page = pages("admin")
    for path in ("/overseer.html", "/annotator.html", "/admin.html"):
        page.goto(path)
        expect(page.get_by_test_id("who")).to_have_text("admin")
        expect(page.get_by_test_id("refused")).to_have_count(0)


def test_the_server_refuses_the_same_calls_made_from_the_pages(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = create_sortie(console, "olga")
    annotator = pages("anna")
    assert (
        fetch_status(
            annotator,
            "POST",
            "/api/sorties",
            {"preset": "easy", "river_seed": 0, "ic_seed": 0, "mode": "gate"},
        )
        == 403
    )
    assert fetch_status(annotator, "POST", f"/api/sorties/{sortie['id']}/start") == 403
    assert fetch_status(annotator, "GET", "/api/users") == 403
    overseer = pages("olga")
    assert fetch_status(overseer, "GET", "/api/users") == 403
    assert (
        fetch_status(
            overseer,
            "POST",
            "/api/users",
            {"username": "eve", "role": "admin", "password": "pw-123456"},
        )
        == 403
    )
    admin = pages("admin")
    assert fetch_status(admin, "GET", "/api/users") == 200
    anonymous = pages()
    anonymous.goto("/")
    assert fetch_status(anonymous, "GET", "/api/sorties") == 401


def test_an_overseer_reads_the_annotator_page_but_may_not_relabel(pages: OpenPage) -> None:
    page = pages("olga")
    page.goto("/annotator.html")
    expect(page.get_by_test_id("refused")).to_have_count(0)
    expect(page.locator("#rl-save")).to_be_disabled()
    expect(page.locator("#relabel-form")).to_contain_text("Only annotators and admins relabel")


def test_a_cookie_request_without_the_csrf_header_is_refused(pages: OpenPage) -> None:
    page = pages("olga")
    status = page.evaluate(
        """async () => {
            const body = JSON.stringify({preset: 'easy', river_seed: 0, ic_seed: 0, mode: 'gate'});
            const res = await fetch('/api/sorties', {method: 'POST', credentials: 'same-origin',
                headers: {'Content-Type': 'application/json'}, body});
            return res.status;
        }"""
    )
    assert status == 403


CLOSE_CODE_JS = """async (path) => {
    const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${path}`;
    return await new Promise((resolve) => {
        const socket = new WebSocket(url);
        socket.addEventListener('close', (event) => resolve(event.code));
    });
}"""


def test_a_refused_websocket_shows_the_page_its_close_code(pages: OpenPage) -> None:
    # A refusal at the handshake would reach the page as 1006 (no reason at all): the
    # overseer page could not tell "stop retrying" from a network drop.
    anonymous = pages()
    anonymous.goto("/")
    assert anonymous.evaluate(CLOSE_CODE_JS, "/api/sorties/1/ws") == 4401
    annotator = pages("anna")
    annotator.goto("/annotator.html")
    assert annotator.evaluate(CLOSE_CODE_JS, "/api/sorties/1/ws") == 4403
    overseer = pages("olga")
    overseer.goto("/overseer.html")
    assert overseer.evaluate(CLOSE_CODE_JS, "/api/sorties/987654/ws") == 4404
