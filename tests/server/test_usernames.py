"""Over the API a username is one user whatever its case: no ``Admin`` beside ``admin``,
and ``ADMIN`` logs in as ``admin`` (so failures as ``ADMIN`` count against ``admin``
because they are ``admin``'s, not by accident of a lower-cased key)."""

from __future__ import annotations

import pytest

from tests.server.conftest import ADMIN_PASSWORD, PASSWORDS

pytestmark = pytest.mark.timeout(120)


def test_a_name_taken_in_another_case_is_a_409_saying_so(server, tokens):
    with server.client(tokens.admin) as c:
        before = len(c.get("/api/users").json())
        for twin in ("Admin", "ADMIN", "Olga"):
            r = c.post("/api/users", json={"username": twin, "role": "admin", "password": "x" * 8})
            assert r.status_code == 409, r.text
            assert "usernames ignore case" in r.json()["detail"]
        assert len(c.get("/api/users").json()) == before


def test_a_login_in_another_case_is_the_same_user(server, tokens):
    with server.client() as c:
        for spelled in ("ADMIN", "Admin"):
            r = c.post("/api/auth/login", json={"username": spelled, "password": ADMIN_PASSWORD})
            assert r.status_code == 200, r.text
            assert r.json()["user"]["username"] == "admin"
        wrong = c.post("/api/auth/login", json={"username": "OLGA", "password": "not-hers"})
        assert wrong.status_code == 401
        right = c.post("/api/auth/login", json={"username": "OLGA", "password": PASSWORDS["olga"]})
        assert right.status_code == 200 and right.json()["user"]["username"] == "olga"


def test_control_is_handed_over_by_name_in_any_case(server, tokens):
    with server.client(tokens.overseer) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 4}).json()["id"]
        try:
            r = c.post(f"/api/sorties/{sid}/control/handover", json={"username": "OSCAR"})
            assert r.status_code == 200, r.text
            assert r.json()["controller"] == "oscar"
        finally:
            c.post(f"/api/sorties/{sid}/stop")
