"""One real `spar serve` and one headless Chromium for the whole browser suite; each test
opens its own browser contexts (own cookies) and its own sorties."""

from __future__ import annotations

import re
import secrets
from collections.abc import Callable, Iterator
from typing import Any
from urllib.parse import unquote

import pytest
from playwright.sync_api import Browser, Page, StorageState, expect, sync_playwright

from tests.polling import wait_for as wait_for  # the page tests import it from here
from tests.web.console_pages import (
    CHROMIUM,
    CHROMIUM_ARGS,
    HOME,
    WAIT_MS,
    log_in,
    open_page,
    resume_session,
    shoot,
)
from tests.web.live_console import LiveConsole, running_console

# username -> role; the admin exists from the first start (SPAR_ADMIN_PASSWORD).
ROLES = {"olga": "overseer", "oscar": "overseer", "anna": "annotator", "admin": "admin"}

OpenPage = Callable[..., Page]
# The 3-D map's page: through the console's own origin (server.map.proxy), never viser's port.
MAP_PAGE = re.compile(r"^https?://[^/]+/map(/|\?|$)")


@pytest.fixture(scope="package")
def passwords() -> dict[str, str]:
    return {name: secrets.token_urlsafe(12) for name in ROLES}


@pytest.fixture(scope="package")
def console(
    tmp_path_factory: pytest.TempPathFactory, passwords: dict[str, str]
) -> Iterator[LiveConsole]:
    data_dir = tmp_path_factory.mktemp("spar-data")
    with running_console(data_dir, passwords["admin"]) as live:
        live.login("admin", passwords["admin"])
        for name, role in ROLES.items():
            if name == "admin":
                continue
            body = {"username": name, "role": role, "password": passwords[name]}
            res = live.call("admin", "POST", "/api/users", json=body)
            assert res.status_code == 201, res.text
            live.login(name, passwords[name])
        yield live


# Package scope, not session: Playwright's sync API keeps an asyncio loop running on the
# main thread while it is open, so an ``asyncio.run`` in a later package's test (the
# server's) would fail if the browser outlived tests/web.
@pytest.fixture(scope="package")
def browser() -> Iterator[Browser]:
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: `make system-deps` installs Debian's chromium")
    # A busy 2-core machine can take more than Playwright's default 5 s to show a change.
    expect.set_options(timeout=WAIT_MS)
    with sync_playwright() as pw:
        launched = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield launched
        launched.close()


@pytest.fixture(scope="package")
def sessions() -> dict[str, StorageState]:
    """Cookies of a login through the form, per user, reused by later pages (a login
    costs a deliberately slow password hash; the form itself is tested in test_login)."""
    return {}


@pytest.fixture
def pages(
    browser: Browser,
    console: LiveConsole,
    passwords: dict[str, str],
    sessions: dict[str, StorageState],
    request: pytest.FixtureRequest,
) -> Iterator[OpenPage]:
    """open_as(username=None, next_path=None, fresh=False, with_map=False): a new page
    logged in as ``username`` (through the form when ``fresh`` or the first time), or
    anonymous; the 3-D map's iframe stays empty unless ``with_map``.

    At the end every page is photographed, and the test fails if any page threw an
    uncaught script error."""
    opened: list[Page] = []
    errors: list[str] = []
    map_pattern = MAP_PAGE

    def open_as(
        username: str | None = None,
        next_path: str | None = None,
        fresh: bool = False,
        with_map: bool = False,
    ) -> Page:
        reuse = username is not None and not fresh and username in sessions
        state = sessions[username] if reuse and username is not None else None
        page = open_page(browser, console.base_url, errors, storage_state=state)
        if not with_map:
            # viser renders WebGL in software here, a core's worth of CPU per page: only
            # the test that checks the map loads it.
            page.context.route(map_pattern, lambda route: route.abort())
        opened.append(page)
        if username is None:
            return page
        if reuse:
            resume_session(
                page, username, unquote(next_path) if next_path else HOME[ROLES[username]]
            )
            return page
        log_in(page, username, passwords[username], next_path=next_path)
        if not fresh:
            sessions[username] = page.context.storage_state()
        return page

    yield open_as
    for i, page in enumerate(opened):
        if not page.is_closed():
            shoot(page, f"{request.node.name}-{i}-end")
    for page in opened:
        page.context.close()
    assert not errors, f"uncaught script errors: {errors}"


def create_sortie(console: LiveConsole, username: str, **fields: Any) -> dict[str, Any]:
    """POST /api/sorties as ``username`` (gate mode on the medium river unless told)."""
    body = {"preset": "medium", "river_seed": 7, "ic_seed": 0, "mode": "gate", **fields}
    res = console.call(username, "POST", "/api/sorties", json=body)
    assert res.status_code == 201, res.text
    return dict(res.json())


def steps_of(console: LiveConsole, username: str, sortie_id: int, **query: Any) -> dict[str, Any]:
    """GET /api/sorties/{id}/steps as ``username`` (all pages)."""
    items: list[dict[str, Any]] = []
    offset = 0
    while True:
        res = console.call(
            username,
            "GET",
            f"/api/sorties/{sortie_id}/steps",
            params={**query, "offset": offset, "limit": 100},
        )
        assert res.status_code == 200, res.text
        page = res.json()
        items += page["items"]
        offset += len(page["items"])
        if not page["items"] or offset >= page["total"]:
            return {"items": items, "total": page["total"]}
