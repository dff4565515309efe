"""Schemathesis over every operation of a real ``spar serve``: never a 5xx, and every
answer is one the OpenAPI document declares (status code, content type, body schema,
headers, ``Allow`` on a method the path does not have).

One ``spar serve`` subprocess on free ports serves the whole module. Each operation is
fuzzed twice, with an admin's bearer token and with no credentials, from a fixed seed
and a bounded number of examples, so the run is the same on every machine and takes a
few minutes on two cores (the case count is printed at the end of the module).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from schemathesis.config import SchemathesisConfig

from server.embedded import free_port
from tests.polling import wait_for

SPAR = Path(sys.executable).with_name("spar")
ADMIN_PASSWORD = "fuzz-admin-password"
# Hypothesis examples per operation and credential (the coverage phase's boundary cases,
# one per schema edge, come on top).
MAX_EXAMPLES = 25
SEED = 18  # issue 18: any fixed value; a failure reproduces with the same one
# What a response must satisfy; ``positive_data_acceptance`` and friends are left out:
# a random id is rightly a 404, a random sortie is rightly refused (409) when too many fly.
CHECKS = (
    "not_a_server_error",
    "status_code_conformance",
    "content_type_conformance",
    "response_schema_conformance",
    "response_headers_conformance",
    "unsupported_method",
    "allow_header_conformance",
)
# Integers at the store's edge (a 64-bit signed column) mixed into every generated integer:
# in positive cases when the schema admits them (an id with no maximum: the OverflowError
# of issue 18), in negative ones when it does not (then a 422 is the only right answer).
STORAGE_EDGES = [2**63 - 1, 2**63, -(2**63) - 1, 2**64]
# Operations after which the admin's token may be gone (it logged out, revoked itself).
REVOKING = {("POST", "/api/auth/logout"), ("DELETE", "/api/tokens/{token_id}")}

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


@dataclass
class Console:
    """The fuzzed server, and the admin's tokens: ``token`` is the one cases are sent
    with (a fuzzed logout or revocation may end it); ``reserve`` is never sent by a case
    and only mints the next ``token``, so the run needs no second login (whose outcome
    would depend on the login limiter, which the fuzzer exercises too)."""

    url: str
    admin_id: int = 0
    reserve: str = ""
    reserve_id: int = 0
    token: str = ""
    cases: dict[str, int] = field(default_factory=dict)

    def start(self) -> None:
        r = httpx.post(
            f"{self.url}/api/auth/login",
            json={"username": "admin", "password": ADMIN_PASSWORD},
            timeout=30,
        )
        r.raise_for_status()
        self.reserve = r.json()["token"]
        self.admin_id = int(r.json()["user"]["id"])
        tokens = self._as_reserve("GET", f"/api/users/{self.admin_id}/tokens").json()
        self.reserve_id = max(int(t["id"]) for t in tokens)  # the session just issued
        self.mint()

    def mint(self) -> None:
        """A new API token for the cases, issued with the reserve."""
        r = self._as_reserve("POST", f"/api/users/{self.admin_id}/tokens", json={"name": "fuzz"})
        self.token = r.json()["token"]

    def ensure_token(self) -> None:
        """A new token when a fuzzed logout or revocation ended the one in use."""
        me = httpx.get(
            f"{self.url}/api/auth/me",
            headers={"Authorization": f"Bearer {self.token}"},
            timeout=30,
        )
        if me.status_code == 401:
            self.mint()

    def _as_reserve(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        headers = {"Authorization": f"Bearer {self.reserve}"}
        r = httpx.request(method, f"{self.url}{path}", headers=headers, timeout=30, **kwargs)
        r.raise_for_status()
        return r

    def count(self, who: str) -> None:
        self.cases[who] = self.cases.get(who, 0) + 1


@pytest.fixture(scope="module")
def console(
    tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[Console]:
    data_dir = tmp_path_factory.mktemp("fuzzed-console")
    port, map_port = free_port(), free_port()
    env = {
        **os.environ,
        "SPAR_DATA_DIR": str(data_dir),
        "SPAR_ADMIN_PASSWORD": ADMIN_PASSWORD,
        # Fuzzed sorties fly: two at a time keep the two cores for the fuzzer.
        "SPAR_MAX_LIVE_SORTIES": "2",
        "SPAR_SQLITE_SYNCHRONOUS": "NORMAL",
    }
    env.pop("SPAR_DATABASE_URL", None)
    log = (data_dir / "serve.log").open("w")
    proc = subprocess.Popen(
        [str(SPAR), "serve", "--port", str(port), "--map-port", str(map_port)],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"

    def ready() -> bool:
        assert proc.poll() is None, (data_dir / "serve.log").read_text()
        try:
            return bool(httpx.get(f"{url}/api/ready", timeout=2).json().get("ready"))
        except httpx.HTTPError:
            return False

    try:
        wait_for(ready, timeout_s=90, what="spar serve to be ready")
        live = Console(url)
        served = httpx.get(f"{url}/openapi.json", timeout=10).json()
        assert served == _document(), "spar serve serves another OpenAPI document"
        live.start()
        yield live
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
    # Said once, at the end, whatever the outcome, past pytest's output capture.
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():
            total = sum(live.cases.values())
            reporter.write_line(f"\nschemathesis: {total} cases sent ({live.cases})")


def _document() -> dict[str, Any]:
    """The OpenAPI document of this code (the fixture checks ``spar serve`` serves it)."""
    from server.app import create_app
    from server.settings import ServerSettings

    return create_app(ServerSettings(map_enabled=False), announce=False).openapi()


def _fuzz_schema() -> Any:
    config = SchemathesisConfig.from_dict(
        {
            "seed": SEED,
            "dictionaries": {"storage-edges": {"values": STORAGE_EDGES}},
            "generation": {
                "dictionaries": {"integer": {"dictionary": "storage-edges", "probability": 0.2}},
                "max-examples": MAX_EXAMPLES,
                "deterministic": True,
                "no-shrink": True,  # a failure is reported as found: bounded time
                "database": "none",
                "mode": "all",
            },
            "phases": {"stateful": {"enabled": False}},
            "checks": {"enabled": False, **{name: {"enabled": True} for name in CHECKS}},
            "request-timeout": 30,
        }
    )
    return schemathesis.openapi.from_dict(_document(), config=config)


# Built when pytest collects this module, as schemathesis' pytest plugin needs (one test
# per operation); the requests go to the subprocess, whose port is known only later.
# (schemathesis.pytest.from_fixture, which would load the schema from the running server,
# sets pytest's Node._nodeid, which pytest 9 no longer has.)
schema = _fuzz_schema()


def _names_id(case: Any, name: str, row_id: int) -> bool:
    value = (case.path_parameters or {}).get(name)
    try:
        return int(str(value)) == row_id
    except ValueError:
        return False


@schema.parametrize()
def test_every_operation_as_an_admin(case: Any, console: Console) -> None:
    # Demoting, disabling or re-passwording the fuzzing admin, or revoking the reserve
    # token, would end the run's credentials, not find a bug: neither is ever the target
    # (however its id is spelled: 1, "1", "01" all reach it).
    if case.method.upper() == "PATCH" and _names_id(case, "user_id", console.admin_id):
        case.path_parameters["user_id"] = console.admin_id + 10_000
    if case.method.upper() == "DELETE" and _names_id(case, "token_id", console.reserve_id):
        case.path_parameters["token_id"] = console.reserve_id + 10_000
    console.count("admin")
    case.call_and_validate(
        base_url=console.url, headers={"Authorization": f"Bearer {console.token}"}
    )
    if (case.method.upper(), case.path) in REVOKING:
        console.ensure_token()


@schema.parametrize()
def test_every_operation_without_credentials(case: Any, console: Console) -> None:
    console.count("anonymous")
    case.call_and_validate(base_url=console.url)
