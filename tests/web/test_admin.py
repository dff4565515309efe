"""The admin page: create a user, change their role, disable them, issue a token that is
shown once and revoke it (it stops working at once); the active checkpoint is marked."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import expect

from tests.web.conftest import OpenPage, create_sortie, wait_for
from tests.web.console_pages import shoot
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test


def test_users_and_tokens_from_the_admin_page(pages: OpenPage, console: LiveConsole) -> None:
    page = pages("admin")
    page.fill("#nu-name", "tess")
    page.select_option("#nu-role", "annotator")
    page.fill("#nu-password", "tess-secret-pw")
    page.click("#user-form button[type=submit]")
    row = page.locator("#users-table tbody tr", has_text="tess")
    expect(row).to_have_count(1)
    expect(page.get_by_test_id("role-tess")).to_have_value("annotator")

    page.get_by_test_id("role-tess").select_option("overseer")
    expect(page.get_by_test_id("role-tess")).to_have_value("overseer")
    users = console.call("admin", "GET", "/api/users").json()
    tess = next(u for u in users if u["username"] == "tess")
    assert tess["role"] == "overseer"

    row.get_by_role("button", name="tokens").click()
    page.fill("#nt-name", "ci-bot")
    page.click("#token-form button[type=submit]")
    token = page.get_by_test_id("new-token").inner_text().strip()
    assert token
    shoot(page, "admin-token-once")
    with httpx.Client(
        base_url=console.base_url, headers={"Authorization": f"Bearer {token}"}
    ) as http:
        me = http.get("/api/auth/me")
        assert me.status_code == 200 and me.json()["username"] == "tess"
        token_row = page.locator("#tokens-table tbody tr", has_text="ci-bot")
        token_row.get_by_role("button", name="Revoke").click()
        expect(token_row).to_contain_text("revoked")
        expect(page.get_by_test_id("new-token")).to_be_hidden()
        assert http.get("/api/auth/me").status_code == 401

    page.get_by_test_id("toggle-tess").click()
    expect(row).to_contain_text("disabled")
    login = httpx.post(
        f"{console.base_url}/api/auth/login",
        json={"username": "tess", "password": "tess-secret-pw"},
    )
    assert login.status_code == 401


def test_checkpoints_show_which_is_active(pages: OpenPage, console: LiveConsole) -> None:
    active = console.call("admin", "GET", "/api/checkpoints/active").json()
    page = pages("admin")
    row = page.locator(f"#ckpt-table tbody tr[data-id='{active['id']}']")
    expect(row).to_contain_text("ACTIVE")
    expect(row).to_contain_text(active["method"])
    expect(page.locator("#ckpt-table tbody tr", has_text="ACTIVE")).to_have_count(1)


def test_queue_a_retrain_follow_it_and_cancel_it(pages: OpenPage, console: LiveConsole) -> None:
    sortie = create_sortie(console, "olga", river_seed=31, mode="auto", step_hz=20)
    assert console.call("olga", "POST", f"/api/sorties/{sortie['id']}/start").status_code == 200
    wait_for(
        lambda: console.call("olga", "GET", f"/api/sorties/{sortie['id']}").json()["steps"] >= 3,
        what="3 auto steps",
    )
    console.call("olga", "POST", f"/api/sorties/{sortie['id']}/stop")
    page = pages("admin")
    page.fill("#nj-sorties", f"{sortie['id']}")
    page.select_option("#nj-method", "SPAR-H")
    page.click("#job-form button[type=submit]")
    jobs = console.call("admin", "GET", "/api/jobs").json()
    job = next(j for j in jobs if j["sortie_ids"] == [sortie["id"]])
    row = page.locator(f"#jobs-table tbody tr[data-id='{job['id']}']")
    expect(row).to_contain_text("queued")  # no worker runs in this test: it waits
    expect(row).to_contain_text("SPAR-H")
    shoot(page, "admin-job-queued")
    row.get_by_role("button", name="Cancel").click()
    expect(row).to_contain_text("cancelled")
    assert console.call("admin", "GET", f"/api/jobs/{job['id']}").json()["status"] == "cancelled"


def test_a_refused_rollback_shows_the_servers_reason(pages: OpenPage, console: LiveConsole) -> None:
    active = console.call("admin", "GET", "/api/checkpoints/active").json()
    page = pages("admin")
    expect(page.locator("#ckpt-table tbody tr", has_text="ACTIVE")).to_have_count(1)
    page.click("#rollback")  # the shipped novice has no parent to go back to
    expect(page.locator("#error-bar")).to_contain_text("409")
    assert console.call("admin", "GET", "/api/checkpoints/active").json()["id"] == active["id"]
