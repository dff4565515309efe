"""The API's promises about itself, read off its OpenAPI document and checked on the wire:
numbers within what the store holds, error answers declared as given, methods as listed.

The document is the specification here, so a route added tomorrow is held to the same
rules without being named in this file.
"""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from server.app import create_app
from server.settings import ServerSettings

pytestmark = pytest.mark.timeout(180)

# What SQLite's INTEGER and PostgreSQL's BIGINT hold (server.api.params says the same).
SQL_INT_MAX, SQL_INT_MIN = 2**63 - 1, -(2**63)
TOO_BIG = SQL_INT_MAX + 1  # 9223372036854775808: one past a 64-bit signed integer
# Integers that never reach the store, each validated by what it configures.
NOT_STORED_INTEGERS = {"SegmenterParamsIn": "the segmenter's own ranges (hue 0..179, ...)"}
ERROR_REFS = {"#/components/schemas/ErrorOut", "#/components/schemas/ValidationErrorOut"}


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return create_app(ServerSettings(map_enabled=False), announce=False).openapi()


def _operations(doc: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [
        (method.upper(), path, op)
        for path, ops in doc["paths"].items()
        for method, op in ops.items()
    ]


def _resolve(doc: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in schema:
        schema = doc["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
    return schema


def _integers(doc: dict[str, Any], schema: dict[str, Any], where: str) -> list[tuple[str, dict]]:
    """Every integer schema inside ``schema`` (refs, unions and arrays followed)."""
    ref = schema.get("$ref", "")
    if ref.rsplit("/", 1)[-1] in NOT_STORED_INTEGERS:
        return []
    schema = _resolve(doc, schema)
    found: list[tuple[str, dict]] = [(where, schema)] if schema.get("type") == "integer" else []
    for part in schema.get("anyOf", []) + schema.get("allOf", []):
        found += _integers(doc, part, where)
    if "items" in schema:
        found += _integers(doc, schema["items"], f"{where}[]")
    for name, prop in schema.get("properties", {}).items():
        found += _integers(doc, prop, f"{where}.{name}")
    return found


def test_every_integer_an_operation_takes_fits_a_64_bit_column(doc):
    unbounded = []
    for method, path, op in _operations(doc):
        places = [(f"{p['in']}.{p['name']}", p["schema"]) for p in op.get("parameters", [])]
        body = op.get("requestBody", {}).get("content", {}).get("application/json")
        if body:
            places.append(("body", body["schema"]))
        for where, schema in places:
            for field, integer in _integers(doc, schema, where):
                low, high = integer.get("minimum"), integer.get("maximum")
                if low is None or high is None or low < SQL_INT_MIN or high > SQL_INT_MAX:
                    unbounded.append(f"{method} {path} {field}: [{low}, {high}]")
    assert unbounded == []


def _with_too_big(doc, path: str, op: dict[str, Any]) -> list[tuple[str, str, dict]]:
    """(name, URL, query) per integer parameter of ``op``, that one set one past the
    range and every other path parameter to 1."""
    params = op.get("parameters", [])
    integers = [p for p in params if _integers(doc, p["schema"], p["name"])]
    out = []
    for target in integers:
        url = path
        for p in (p for p in params if p["in"] == "path"):
            url = url.replace("{" + p["name"] + "}", str(TOO_BIG if p is target else 1))
        query = {target["name"]: TOO_BIG} if target["in"] == "query" else {}
        out.append((target["name"], url, query))
    return out


def test_an_id_or_offset_past_64_bits_is_a_422_naming_it_on_every_route(server, tokens, doc):
    seen = 0
    with server.client(tokens.admin) as c:
        for method, path, op in _operations(doc):
            for name, url, query in _with_too_big(doc, path, op):
                r = c.request(method, url, params=query, json={} if "requestBody" in op else None)
                seen += 1
                assert r.status_code == 422, (method, url, query, r.status_code, r.text)
                assert name in r.json()["detail"], r.text
    assert seen >= 21  # every id and offset the API takes in a path or a query


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/sorties", {"preset": "easy", "checkpoint_id": TOO_BIG}),
        ("/api/jobs", {"sortie_ids": [TOO_BIG]}),
        ("/api/jobs", {"sortie_ids": [1], "parent_id": TOO_BIG}),
        ("/api/checkpoints/rollback", {"to": TOO_BIG}),
    ],
)
def test_an_id_past_64_bits_in_a_body_is_a_422(server, tokens, path, body):
    with server.client(tokens.admin) as c:
        r = c.post(path, json=body)
    assert r.status_code == 422, r.text
    assert "less than or equal to 9223372036854775807" in r.json()["detail"]


def test_every_error_answer_is_declared_with_the_body_it_has(doc):
    wrong = []
    for method, path, op in _operations(doc):
        for status, response in op["responses"].items():
            if not 400 <= int(status) < 500:
                continue
            schema = response.get("content", {}).get("application/json", {}).get("schema", {})
            if schema.get("$ref") not in ERROR_REFS:
                wrong.append(f"{method} {path} {status}: {schema}")
    assert wrong == []
    assert "HTTPValidationError" not in doc["components"]["schemas"]  # detail as a list


def test_a_422_is_a_reason_and_the_list_of_fields_as_declared(server, doc):
    with server.client() as c:
        r = c.post("/api/auth/login", json={"username": "x"})
    assert r.status_code == 422
    assert r.json()["detail"] == "body.password: Field required"
    assert r.json()["errors"][0]["loc"] == ["body", "password"]
    declared = doc["components"]["schemas"]["ValidationErrorOut"]["properties"]
    assert declared["detail"]["type"] == "string"


def test_a_method_a_path_lacks_is_a_405_naming_every_method_it_has(server, doc):
    with httpx.Client(base_url=server.url, timeout=10) as c:
        for path, ops in doc["paths"].items():
            url = path.replace("{sha256}", "a" * 64)
            for name in ("sortie_id", "t", "step_id", "user_id", "token_id", "job_id"):
                url = url.replace("{" + name + "}", "1")
            url = url.replace("{checkpoint_id}", "1")
            r = c.options(url)
            assert r.status_code == 405, (url, r.status_code, r.text)
            allowed = {m.strip() for m in r.headers["allow"].split(",")}
            assert allowed == {m.upper() for m in ops}, (url, r.headers["allow"])
            assert r.headers["content-type"] == "application/json"


def test_an_unknown_api_path_is_a_json_404_not_a_page(server):
    with httpx.Client(base_url=server.url, timeout=10) as c:
        r = c.get("/api/no-such-thing")
        assert r.status_code == 404 and r.json() == {"detail": "Not Found"}
        assert c.get("/").status_code == 200  # the pages are still served at /


def test_every_rest_route_parses_bodies_strictly_and_is_documented(doc):
    from server.api.strict_json import StrictJSONRoute
    from server.app import api_routes

    routes = api_routes()
    assert all(isinstance(r.route, StrictJSONRoute) for r in routes)
    documented = {(method, path) for method, path, _op in _operations(doc)}
    assert {(m, r.path_format) for r in routes for m in r.route.methods or ()} == documented
