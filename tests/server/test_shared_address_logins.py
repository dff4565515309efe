"""Failed logins stop the guessing, not the people: one name's failures from a shared
address lock nobody else there, a spoofed X-Forwarded-For changes nothing, and only a
proxy named in SPAR_TRUSTED_PROXIES may say who the client is."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy import select

from server.embedded import LiveServer, live_server
from storage.models import AuditEvent

pytestmark = pytest.mark.timeout(180)

PASSWORD = "admin-pass-1"
OLGA = "olga-pass-1"


def _console(data_dir, trusted_proxies: tuple[str, ...] = ()):
    """A console with small limits: 3 failures per name and address, 5 per name, 6 per
    address (in 300 s)."""
    return live_server(
        data_dir,
        admin_password=PASSWORD,
        login_max_failures=3,
        login_name_max_failures=5,
        login_address_max_failures=6,
        trusted_proxies=list(trusted_proxies),
    )


@pytest.fixture(scope="module")
def limited(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    data = tmp_path_factory.mktemp("limited")
    with _console(data) as live:
        token = live.login("admin", PASSWORD)
        with live.client(token) as c:
            body = {"username": "olga", "role": "overseer", "password": OLGA}
            assert c.post("/api/users", json=body).status_code == 201
        yield live


def _login(live: LiveServer, name: str, password: str, forwarded: str | None = None) -> int:
    headers = {"X-Forwarded-For": forwarded} if forwarded else {}
    with live.client() as c:
        r = c.post(
            "/api/auth/login", json={"username": name, "password": password}, headers=headers
        )
        return r.status_code


def test_failures_for_one_name_do_not_lock_others_on_the_same_address(limited):
    codes = [_login(limited, "mallory", "wrong-guess") for _ in range(4)]
    assert codes == [401, 401, 401, 429]
    assert _login(limited, "olga", OLGA) == 200  # the same address (loopback), her password
    assert _login(limited, "admin", PASSWORD) == 200


def test_a_spoofed_forwarded_for_neither_hides_nor_frames_the_client(limited):
    # Each guess claims another address: the console counts them all against the peer.
    codes = [
        _login(limited, f"spray{n}", "wrong-guess", forwarded=f"198.51.100.{n}") for n in range(8)
    ]
    assert 429 in codes and codes.index(429) <= 6  # the address limit
    assert _login(limited, "someone-new", "x", forwarded="198.51.100.200") == 429
    assert _login(limited, "olga", OLGA) == 200  # she logged in from here before
    with limited.state.store.sessions() as s:
        sources = {
            e.detail["from"]
            for e in s.scalars(select(AuditEvent).where(AuditEvent.action == "auth.login_failed"))
        }
    assert sources == {"127.0.0.1"}  # the peer, never what the header claimed


def test_a_trusted_proxy_names_the_client(tmp_path):
    with _console(tmp_path, trusted_proxies=("127.0.0.1",)) as live:
        codes = [_login(live, "admin", "wrong", forwarded="10.1.1.1") for _ in range(4)]
        assert codes == [401, 401, 401, 429]
        # Another client behind the same proxy is another address: not locked.
        assert _login(live, "admin", PASSWORD, forwarded="10.2.2.2") == 200
        with live.state.store.sessions() as s:
            failed = s.scalars(select(AuditEvent).where(AuditEvent.action == "auth.login_failed"))
            assert {e.detail["from"] for e in failed} == {"10.1.1.1"}
