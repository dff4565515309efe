"""Every route, every role, and nobody: 401 without credentials, 403 for the wrong role.

The matrix below is the specification; the first test fails when a route is added to
the app without being added here.
"""

from __future__ import annotations

import pytest

from tests.server.conftest import ADMIN_PASSWORD

ADMIN, OVERSEER, ANNOTATOR = "admin", "overseer", "annotator"
ALL = {ADMIN, OVERSEER, ANNOTATOR}
FLY = {ADMIN, OVERSEER}
LABEL = {ADMIN, ANNOTATOR}
PUBLIC = None  # no credentials needed

# (method, path template) -> roles allowed; {sid}, {t}, {step}, {uid}, {tid}, {sha} are filled in.
MATRIX: dict[tuple[str, str], set[str] | None] = {
    ("GET", "/api/health"): PUBLIC,
    ("GET", "/api/ready"): PUBLIC,
    ("POST", "/api/auth/login"): PUBLIC,
    ("POST", "/api/auth/logout"): ALL,
    ("GET", "/api/auth/me"): ALL,
    ("GET", "/api/console"): ALL,
    ("POST", "/api/sorties"): FLY,
    ("GET", "/api/sorties"): ALL,
    ("GET", "/api/sorties/{sortie_id}"): ALL,
    ("POST", "/api/sorties/{sortie_id}/start"): FLY,
    ("POST", "/api/sorties/{sortie_id}/pause"): FLY,
    ("POST", "/api/sorties/{sortie_id}/resume"): FLY,
    ("POST", "/api/sorties/{sortie_id}/estop"): FLY,
    ("POST", "/api/sorties/{sortie_id}/stop"): FLY,
    ("POST", "/api/sorties/{sortie_id}/control/take"): FLY,
    ("POST", "/api/sorties/{sortie_id}/control/release"): FLY,
    ("POST", "/api/sorties/{sortie_id}/control/handover"): FLY,
    ("POST", "/api/sorties/{sortie_id}/decisions"): FLY,
    ("GET", "/api/sorties/{sortie_id}/steps"): ALL,
    ("GET", "/api/sorties/{sortie_id}/steps/{t}"): ALL,
    ("POST", "/api/steps/{step_id}/relabels"): LABEL,
    ("GET", "/api/steps/{step_id}/relabels"): ALL,
    ("GET", "/api/frames/{sha256}"): ALL,
    ("GET", "/api/checkpoints"): ALL,
    ("GET", "/api/checkpoints/active"): ALL,
    ("GET", "/api/users"): {ADMIN},
    ("POST", "/api/users"): {ADMIN},
    ("PATCH", "/api/users/{user_id}"): {ADMIN},
    ("GET", "/api/users/{user_id}/tokens"): {ADMIN},
    ("POST", "/api/users/{user_id}/tokens"): {ADMIN},
    ("DELETE", "/api/tokens/{token_id}"): {ADMIN},
    ("GET", "/api/audit"): {ADMIN},
    # Retraining (issue 11): admin only.
    ("POST", "/api/jobs"): {ADMIN},
    ("GET", "/api/jobs"): {ADMIN},
    ("GET", "/api/jobs/{job_id}"): {ADMIN},
    ("POST", "/api/jobs/{job_id}/cancel"): {ADMIN},
    ("GET", "/api/checkpoints/{checkpoint_id}"): {ADMIN},
    ("GET", "/api/checkpoints/{checkpoint_id}/gate"): {ADMIN},
    ("GET", "/api/checkpoints/{checkpoint_id}/lineage"): {ADMIN},
    ("POST", "/api/checkpoints/{checkpoint_id}/promote"): {ADMIN},
    ("POST", "/api/checkpoints/rollback"): {ADMIN},
    ("POST", "/api/sorties/{sortie_id}/online"): FLY,
    ("GET", "/api/sorties/{sortie_id}/online"): FLY,
    ("GET", "/api/stats/interventions"): {ADMIN},
    # The drone (issue 12): take-off and landing fly; the segmenter's tuning is admin's.
    ("GET", "/api/sorties/{sortie_id}/vehicle"): ALL,
    ("POST", "/api/sorties/{sortie_id}/takeoff"): FLY,
    ("POST", "/api/sorties/{sortie_id}/land"): FLY,
    ("GET", "/api/segmenter"): {ADMIN},
    ("PUT", "/api/segmenter"): {ADMIN},
    ("POST", "/api/segmenter/reset"): {ADMIN},
    # Queries (issue 19): the defaults are read by fliers and set by the admin; the
    # controller answers; labels per sortie are admin's, like the intervention rates.
    ("GET", "/api/queries/defaults"): FLY,
    ("PUT", "/api/queries/defaults"): {ADMIN},
    ("POST", "/api/sorties/{sortie_id}/answers"): FLY,
    ("GET", "/api/stats/labels"): {ADMIN},
}

# Bodies that pass validation where one is needed (so an allowed role is not refused
# for its body); path ids point at nothing (an allowed role then gets 404 or 409).
BODIES = {
    ("POST", "/api/auth/login"): {"username": "admin", "password": ADMIN_PASSWORD},
    ("POST", "/api/sorties"): {"preset": "nope"},
    ("POST", "/api/sorties/{sortie_id}/control/handover"): {"username": "nobody"},
    ("POST", "/api/sorties/{sortie_id}/decisions"): {"t": 0},
    ("POST", "/api/steps/{step_id}/relabels"): {"intervened": False, "reason": "x"},
    ("POST", "/api/users"): {"username": "x", "role": "bogus", "password": "12345678"},
    ("PATCH", "/api/users/{user_id}"): {},
    ("POST", "/api/users/{user_id}/tokens"): {"name": "x"},
    ("POST", "/api/jobs"): {"sortie_ids": [999999]},
    ("POST", "/api/checkpoints/{checkpoint_id}/promote"): {},
    ("POST", "/api/checkpoints/rollback"): {"to": 999999},
    ("POST", "/api/sorties/{sortie_id}/online"): {"enabled": True},
    ("PUT", "/api/segmenter"): {"hue_min": 500},  # allowed role: 422 (out of range)
    ("PUT", "/api/queries/defaults"): {"rule": "nope"},  # allowed role: 422 (unknown rule)
    ("POST", "/api/sorties/{sortie_id}/answers"): {"t": 0, "skip": True},
}
FILL = {
    "{sortie_id}": "999999",
    "{t}": "0",
    "{step_id}": "999999",
    "{user_id}": "999999",
    "{token_id}": "999999",
    "{sha256}": "0" * 64,
    "{job_id}": "999999",
    "{checkpoint_id}": "999999",
}


def concrete(path: str) -> str:
    for key, value in FILL.items():
        path = path.replace(key, value)
    return path


def test_every_route_is_in_the_matrix(server):
    paths = server.app.openapi()["paths"]
    routes = {(method.upper(), path) for path, ops in paths.items() for method in ops}
    assert routes == set(MATRIX), (routes - set(MATRIX), set(MATRIX) - routes)


@pytest.mark.parametrize(("method", "path"), sorted(MATRIX))
def test_role_matrix(server, tokens, method, path):
    allowed = MATRIX[(method, path)]
    url = concrete(path)
    body = BODIES.get((method, path))
    with server.client() as anonymous:
        r = anonymous.request(method, url, json=body)
    if allowed is PUBLIC:
        assert r.status_code not in (401, 403), r.text
    else:
        assert r.status_code == 401, (url, r.status_code, r.text)
    for role, token in (
        (ADMIN, tokens.admin),
        (OVERSEER, tokens.overseer),
        (ANNOTATOR, tokens.annotator),
    ):
        if path == "/api/auth/logout":
            continue  # would end the fixture's sessions; covered by test_logout below
        with server.client(token) as c:
            r = c.request(method, url, json=body)
        if allowed is PUBLIC or role in allowed:
            assert r.status_code not in (401, 403), (role, url, r.status_code, r.text)
        else:
            assert r.status_code == 403, (role, url, r.status_code, r.text)
            assert "role" in r.json()["detail"]


def test_websocket_roles(server, tokens):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    with server.client(tokens.overseer) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 2}).json()["id"]
    try:
        for token, code in ((tokens.annotator, 4403), ("spar_not-a-token", 4401), (None, 4401)):
            url = f"{server.ws_url}/api/sorties/{sid}/ws" + (f"?token={token}" if token else "")
            with connect(url) as ws, pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)  # accepted, then closed with the code (never a 403)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == code
        with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={tokens.admin}") as ws:
            assert '"hello"' in ws.recv(timeout=5)
    finally:
        with server.client(tokens.overseer) as c:
            c.post(f"/api/sorties/{sid}/stop")


def test_cookie_requests_need_the_csrf_header(server, tokens):
    import httpx

    with httpx.Client(base_url=server.url) as browser:
        r = browser.post("/api/auth/login", json={"username": "olga", "password": "overseer-1"})
        csrf = r.json()["csrf_token"]
        assert browser.cookies.get("spar_session") and browser.cookies.get("spar_csrf") == csrf
        assert browser.get("/api/auth/me").json()["username"] == "olga"  # reads need no header
        forged = browser.post("/api/sorties", json={"preset": "easy"})
        assert forged.status_code == 403 and "CSRF" in forged.json()["detail"]
        wrong = browser.post(
            "/api/sorties", json={"preset": "easy"}, headers={"X-CSRF-Token": "0" * 32}
        )
        assert wrong.status_code == 403
        ok = browser.post("/api/sorties", json={"preset": "easy"}, headers={"X-CSRF-Token": csrf})
        assert ok.status_code == 201
        browser.post(f"/api/sorties/{ok.json()['id']}/stop", headers={"X-CSRF-Token": csrf})


def test_logout_and_revocation_stop_a_token_at_once(server, tokens):
    token = server.login("anna", "annotator-1")
    with server.client(token) as c:
        assert c.get("/api/auth/me").status_code == 200
        assert c.post("/api/auth/logout").status_code == 204
        assert c.get("/api/auth/me").status_code == 401
    token = server.login("anna", "annotator-1")
    with server.client(tokens.admin) as admin:
        anna = next(u for u in admin.get("/api/users").json() if u["username"] == "anna")
        live = [
            t
            for t in admin.get(f"/api/users/{anna['id']}/tokens").json()
            if t["revoked_at"] is None
        ]
        for t in live:
            if t["id"] != max(x["id"] for x in live):
                continue
            assert admin.delete(f"/api/tokens/{t['id']}").status_code == 204
    with server.client(token) as c:
        assert c.get("/api/auth/me").status_code == 401


def test_failed_logins_are_rate_limited_and_audited(tmp_path):
    from server.embedded import live_server
    from tests.server.conftest import ADMIN_PASSWORD

    with live_server(tmp_path, admin_password=ADMIN_PASSWORD, login_max_failures=3) as live:
        with live.client() as c:
            codes = [
                c.post(
                    "/api/auth/login", json={"username": "admin", "password": "wrong-one"}
                ).status_code
                for _ in range(4)
            ]
            assert codes == [401, 401, 401, 429]
            limited = c.post(
                "/api/auth/login", json={"username": "admin", "password": ADMIN_PASSWORD}
            )
            assert limited.status_code == 429 and int(limited.headers["retry-after"]) > 0
            unknown = c.post("/api/auth/login", json={"username": "ghost", "password": "whatever1"})
            assert unknown.status_code in (401, 429)
        token = None
        with live.state.store.sessions() as s:
            from sqlalchemy import select

            from storage.models import AuditEvent

            actions = list(s.scalars(select(AuditEvent.action)))
        assert actions.count("auth.login_failed") >= 3
        assert token is None
