"""What keeps the vehicle safe when people and links misbehave: two overseers racing
on one step (exactly one wins), a watcher who does not control, a decision timeout
(the vehicle holds), and a dropped link (the page says so and stops deciding)."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import WebSocketRoute, expect

from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import shoot, wait_executed, wait_open_step
from tests.web.live_console import LiveConsole

WS_PATTERN = re.compile(r".*/api/sorties/\d+/ws.*")

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test


def test_two_overseer_tabs_racing_on_one_step_one_wins(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = create_sortie(console, "olga", river_seed=11)
    first, second = pages("olga"), pages("olga")
    # Each tab's decision is held at its socket until both are in, then both go at once:
    # a real race on t=0, whatever the machine's load does to the two key presses.
    held: list[tuple[WebSocketRoute, str | bytes]] = []

    def route(ws: WebSocketRoute) -> None:
        server = ws.connect_to_server()

        def from_page(message: str | bytes) -> None:
            if isinstance(message, str) and '"decide"' in message:
                held.append((server, message))
            else:
                server.send(message)

        ws.on_message(from_page)

    for page in (first, second):
        page.route_web_socket(WS_PATTERN, route)
        page.goto(f"/overseer.html?sortie={sortie['id']}")
        expect(page.get_by_test_id("link")).to_have_text("link ok")
    first.click("#btn-start")
    for page in (first, second):
        wait_open_step(page, 0)
    first.keyboard.press("Space")  # approve
    second.keyboard.press("a")
    second.keyboard.press("Enter")  # override: yaw left

    def both_held() -> bool:
        first.wait_for_timeout(50)  # Playwright delivers the socket callbacks while it waits
        return len(held) == 2

    wait_for(both_held, 10, "both decisions to reach the sockets")
    for server, message in held:
        server.send(message)
    for page in (first, second):
        wait_executed(page, 0)
    step = console.call("olga", "GET", f"/api/sorties/{sortie['id']}/steps/0").json()
    assert steps_of(console, "olga", sortie["id"])["total"] == 1
    winner, loser = (second, first) if step["intervened"] else (first, second)
    if step["intervened"]:
        assert step["human_action"] == [1, 0, 1, 1]
    expect(loser.locator("#error-bar")).to_contain_text("409")
    expect(winner.locator("#error-bar")).to_have_count(0)
    shoot(loser, "race-loser")


def test_a_second_overseer_watches_but_cannot_decide(pages: OpenPage, console: LiveConsole) -> None:
    sortie = create_sortie(console, "olga", river_seed=12)
    pilot, watcher = pages("olga"), pages("oscar")
    pilot.goto(f"/overseer.html?sortie={sortie['id']}")
    watcher.goto(f"/overseer.html?sortie={sortie['id']}")
    pilot.click("#btn-start")
    wait_open_step(pilot, 0)
    expect(watcher.locator("#proposal-what")).to_have_text("space flies t=0:")
    expect(watcher.locator("#control-state")).to_contain_text("olga controls")
    expect(watcher.locator("#approve")).to_be_disabled()
    watcher.keyboard.press("Space")  # nothing is sent: the page knows oscar does not control
    res = console.call(
        "oscar", "POST", f"/api/sorties/{sortie['id']}/decisions", json={"t": 0, "action": None}
    )
    assert res.status_code == 409, res.text
    assert steps_of(console, "olga", sortie["id"])["total"] == 0
    pilot.keyboard.press("Space")
    wait_executed(watcher, 0)  # the watcher sees the step the pilot decided
    shoot(watcher, "watcher")


def test_a_decision_timeout_holds_the_vehicle(pages: OpenPage, console: LiveConsole) -> None:
    sortie = create_sortie(console, "olga", river_seed=13, decision_timeout_s=1)
    page = pages("olga")
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    page.click("#btn-start")
    wait_open_step(page, 0)
    expect(page.get_by_test_id("state")).to_contain_text("HOLDING", timeout=10_000)
    expect(page.locator("#topbar")).to_have_attribute("data-tone", "hold")
    shoot(page, "timeout-hold")
    wait_for(
        lambda: (
            console.call("olga", "GET", f"/api/sorties/{sortie['id']}").json()["state"] == "holding"
        ),
        what="the server to report the hold",
    )
    assert steps_of(console, "olga", sortie["id"])["total"] == 0  # nothing flew unapproved
    # The held step is still open: approving it now flies it.
    page.keyboard.press("Space")
    wait_executed(page, 0)
    assert steps_of(console, "olga", sortie["id"])["total"] == 1


def test_a_dropped_link_disables_decisions_and_resumes_on_the_current_step(
    pages: OpenPage, console: LiveConsole
) -> None:
    sortie = create_sortie(console, "olga", river_seed=14)
    page = pages("olga")
    sockets: list[WebSocketRoute] = []
    refuse = {"on": False}

    def route(ws: WebSocketRoute) -> None:
        if refuse["on"]:
            ws.close(code=1011, reason="test: link down")
            return
        ws.connect_to_server()
        sockets.append(ws)

    page.route_web_socket(WS_PATTERN, route)
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    page.click("#btn-start")
    wait_open_step(page, 0)
    refuse["on"] = True
    sockets[-1].close(code=1011, reason="test: link down")
    expect(page.get_by_test_id("link")).to_have_text("LINK LOST")
    expect(page.locator("#topbar")).to_have_attribute("data-tone", "lost")
    expect(page.locator("#approve")).to_be_disabled()
    page.keyboard.press("Space")
    shoot(page, "link-lost")
    assert steps_of(console, "olga", sortie["id"])["total"] == 0
    refuse["on"] = False
    expect(page.get_by_test_id("link")).to_have_text("link ok", timeout=15_000)
    wait_open_step(page, 0)  # the server re-offers the open step on the new link
    page.keyboard.press("Space")
    wait_executed(page, 0)
