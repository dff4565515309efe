"""Logging in through the form, as each role, and what a wrong password shows."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.web.conftest import ROLES, OpenPage
from tests.web.console_pages import HOME

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test


@pytest.mark.parametrize("username", sorted(ROLES))
def test_each_role_logs_in_and_lands_on_its_page(pages: OpenPage, username: str) -> None:
    page = pages(username, fresh=True)
    assert page.url.endswith(HOME[ROLES[username]])
    expect(page.get_by_test_id("refused")).to_have_count(0)
    nav = page.locator(".topbar nav a")
    expected = {
        "overseer": ["Overseer", "Annotator"],
        "annotator": ["Annotator"],
        "admin": ["Overseer", "Annotator", "Admin"],
    }
    expect(nav).to_have_text(expected[ROLES[username]])


def test_wrong_password_says_so_and_stays_on_the_form(pages: OpenPage) -> None:
    page = pages()
    page.goto("/")
    page.fill("#username", "olga")
    page.fill("#password", "not her password")
    page.click("#login-form button[type=submit]")
    expect(page.locator("#error-bar")).to_contain_text("wrong user name or password")
    assert page.url.endswith("/")
    expect(page.locator("#login-form")).to_be_visible()


def test_a_deep_link_survives_the_login(pages: OpenPage, passwords: dict[str, str]) -> None:
    page = pages()
    page.goto("/annotator.html?has_interventions=true")
    page.wait_for_url("**/?next=*")
    page.fill("#username", "anna")
    page.fill("#password", passwords["anna"])
    page.click("#login-form button[type=submit]")
    page.wait_for_url("**/annotator.html?has_interventions=true")
    expect(page.locator("#flt-interv")).to_have_value("true")


def test_log_out_ends_the_session(pages: OpenPage) -> None:
    page = pages("anna", fresh=True)  # logging out revokes this login's token only
    page.get_by_role("button", name="log out").click()
    page.wait_for_url("**/")
    page.goto("/annotator.html")
    page.wait_for_url("**/?next=*")
    expect(page.locator("#login-form")).to_be_visible()
