"""The 3-D map in a real Chromium: refused at /map/ without a session; on the overseer
page, the iframe loads viser's page from the console's own origin, viser's client
connects through the console and renders the scene (its camera reaches viser); the
browser's logout cuts that socket."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest
from playwright.sync_api import expect

from server.connections import LiveConnection
from tests.web.conftest import OpenPage, create_sortie, wait_for
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser rendering viser's WebGL in software


def _map_sockets(console: LiveConsole, username: str) -> list[LiveConnection]:
    """The open map sockets of ``username`` (the console's registry holds them)."""
    user_id = console.call(username, "GET", "/api/auth/me").json()["id"]
    registry = console.state.connections
    with registry._lock:
        conns = [c for cs in registry._by_token.values() for c in cs]
    return [c for c in conns if c.user_id == user_id and c.ws.url.path.startswith("/map")]


def test_the_map_is_refused_without_a_session(pages: OpenPage, console: LiveConsole) -> None:
    page = pages(None, with_map=True)
    answer = page.goto("/map/")
    assert answer is not None and answer.status == 401
    assert "not logged in" in page.content()
    assert "viser" not in page.content().lower()


def test_the_overseer_page_shows_the_map_through_the_console(
    pages: OpenPage, console: LiveConsole
) -> None:
    map_server = console.state.map_server
    assert map_server is not None, "the console started without its 3-D map"
    sortie = create_sortie(console, "olga")
    # A login of its own (fresh): this test logs it out, the shared session stays.
    page = pages("olga", fresh=True, with_map=True)
    viser_page = []
    page.on(
        "response",
        lambda r: viser_page.append(r) if urlsplit(r.url).path == "/map/" else None,
    )
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    expect(page.locator("#map")).to_have_attribute("src", "/map/")
    expect(page.locator("#map-note")).to_be_hidden()  # the iframe's page loaded
    wait_for(lambda: viser_page, what="viser's page fetched")
    fetched = viser_page[0]
    assert fetched.status == 200
    assert urlsplit(fetched.url).netloc == urlsplit(console.base_url).netloc  # one origin
    # viser's client connected through the console's relay and drew the scene: once its
    # canvas has a camera, it reports the camera's pose, which viser then holds.
    # viser's page is 800 KB of script that a loaded 2-core machine takes a while to start.
    wait_for(
        lambda: _map_sockets(console, "olga"),
        timeout_s=90,
        what="the map socket through the console",
    )

    def rendering() -> bool:
        return any(
            c.camera.update_timestamp > 0 for c in map_server.viser_server.get_clients().values()
        )

    wait_for(rendering, timeout_s=120, what="viser's client rendering the scene")

    # Ended first, so that the page has nothing left to fetch when it closes.
    console.call("olga", "POST", f"/api/sorties/{sortie['id']}/stop")
    expect(page.get_by_test_id("state")).to_contain_text("ENDED")
    page.close()  # viser renders in software: one map at a time on this machine
    wait_for(lambda: not _map_sockets(console, "olga"), what="the closed page's map socket")

    # The map alone in a tab of the same session; a logout with that session's cookies
    # while the tab stays open: the server, not a navigation, must cut the map's socket.
    context = page.context
    alone = context.new_page()
    answer = alone.goto("/map/")
    assert answer is not None and answer.status == 200
    wait_for(lambda: _map_sockets(console, "olga"), timeout_s=90, what="the tab's map socket")
    csrf = next(c["value"] for c in context.cookies() if c["name"] == "spar_csrf")
    logout = context.request.post("/api/auth/logout", headers={"X-CSRF-Token": csrf})
    assert logout.status == 204
    wait_for(lambda: not _map_sockets(console, "olga"), what="the logout to cut the map")
    assert not alone.is_closed() and urlsplit(alone.url).path == "/map/"
    alone.close()  # not photographed by the fixture: software WebGL can starve a screenshot
