"""A request body is strict JSON of a bounded size: ``NaN`` and ``Infinity`` are a 422
(never the 500 of an error message that JSON cannot hold), a body over the limit is a
413 read no further, and the largest body a client legitimately sends fits."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator

import pytest
from fastapi.exceptions import RequestValidationError

from core.learn.retrain_types import RetrainConfig
from tests.server.conftest import ADMIN_PASSWORD

pytestmark = pytest.mark.timeout(120)

JSON = {"content-type": "application/json"}
SQL_INT_MAX = 2**63 - 1  # the longest id there is


def _post_raw(client, path: str, raw: str | bytes):
    return client.post(path, content=raw, headers=JSON)


@pytest.mark.parametrize("word", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_number_in_a_login_is_a_422_and_logs_nobody_in(server, word):
    with server.client() as c:
        for password in ("wrong-password", ADMIN_PASSWORD):
            raw = f'{{"username": "admin", "password": "{password}", "z": {word}}}'
            r = _post_raw(c, "/api/auth/login", raw)
            assert r.status_code == 422, r.text
            assert "is not a JSON value" in r.json()["detail"]
            assert "set-cookie" not in r.headers


def test_non_finite_numbers_are_refused_on_relabels_and_sorties(server, tokens):
    with server.client(tokens.admin) as c:
        before = c.get("/api/sorties").json()["total"]
        r = _post_raw(c, "/api/sorties", '{"preset": "easy", "step_hz": Infinity}')
        assert r.status_code == 422, r.text
        assert c.get("/api/sorties").json()["total"] == before
        raw = '{"intervened": false, "label": NaN, "reason": "x"}'
        r = _post_raw(c, "/api/steps/1/relabels", raw)
        assert r.status_code == 422 and "NaN is not a JSON value" in r.json()["detail"]


def test_the_words_inside_a_string_are_text_not_numbers(server, tokens):
    with server.client(tokens.admin) as c:
        r = _post_raw(c, "/api/auth/login", '{"username": "NaN", "password": "Infinity"}')
    assert r.status_code == 401  # parsed and tried: no such user


@pytest.mark.parametrize(
    ("raw", "reason"),
    [
        (b'{"username": "\xff\xfe", "password": "x"}', "not UTF-8"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b"{not json", "Expecting property name"),
    ],
)
def test_a_body_that_is_not_json_is_a_422_with_the_reason(server, raw, reason):
    with server.client() as c:
        r = _post_raw(c, "/api/auth/login", raw[: server.settings.max_body_bytes])
    assert r.status_code == 422, r.text
    assert reason in json.dumps(r.json())


def test_the_422_of_an_input_json_cannot_hold_is_still_written():
    from server.api.errors import validation_error_response

    error = {"type": "finite_number", "loc": ("body", "label"), "msg": "no", "input": float("nan")}
    response = validation_error_response(RequestValidationError([error]))
    assert response.status_code == 422
    assert json.loads(bytes(response.body))["errors"][0]["input"] == "nan"


def test_a_body_over_the_limit_is_a_413_with_the_limit(server):
    limit = server.settings.max_body_bytes
    raw = json.dumps({"username": "x", "password": "p" * limit})
    with server.client() as c:
        r = _post_raw(c, "/api/auth/login", raw)
    assert r.status_code == 413, r.text
    assert str(limit) in r.json()["detail"] and "SPAR_MAX_BODY_BYTES" in r.json()["detail"]


def test_a_chunked_body_is_cut_off_at_the_limit_too(server):
    limit = server.settings.max_body_bytes

    def chunks() -> Iterator[bytes]:  # no Content-Length: the size shows only as it comes
        yield b'{"username": "x", "password": "'
        for _ in range(4 * limit // 1024):
            yield b"p" * 1024
        yield b'"}'

    with server.client() as c:
        r = c.post("/api/auth/login", content=chunks(), headers=JSON)
    assert r.status_code == 413, r.text
    assert "SPAR_MAX_BODY_BYTES" in r.json()["detail"]


def _largest_retrain() -> str:
    """A retrain of as many sorties as a job takes, ids as long as they get, every
    hyperparameter named (core.learn.RetrainConfig)."""
    hyper = {f.name: f.default for f in dataclasses.fields(RetrainConfig)}
    return json.dumps(
        {
            "sortie_ids": [SQL_INT_MAX] * 1000,
            "method": "HG-DAgger",
            "hyperparams": hyper,
            "parent_id": SQL_INT_MAX,
        }
    )


def _largest_relabel() -> str:
    """A relabel whose 2000-character reason is all characters outside the BMP, each
    written as a JSON surrogate pair (12 bytes): the longest a reason gets on the wire."""
    return json.dumps(
        {
            "intervened": True,
            "human_action": [2, 2, 2, 2],
            "label": -1.0,
            "excluded": True,
            "reason": "\U0001f30a" * 2000,
        }
    )


def test_the_largest_legitimate_bodies_fit_under_the_limit(server, tokens):
    limit = server.settings.max_body_bytes
    with server.client(tokens.admin) as c:
        for path, raw in (
            ("/api/jobs", _largest_retrain()),
            ("/api/steps/1/relabels", _largest_relabel()),
        ):
            assert len(raw.encode()) < limit / 2, (path, len(raw))  # room to grow
            r = _post_raw(c, path, raw)
            # Read and judged (no such sortie or step here), not refused unread.
            assert r.status_code in (404, 422), (path, r.status_code, r.text)
            assert "SPAR_MAX_BODY_BYTES" not in r.text
