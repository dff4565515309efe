"""The OpenAPI document declares, per operation, every error it answers and its body.

Which statuses an operation can answer follows from what its route depends on, so a new
route is documented without a list to keep up to date:

- 401: it needs a principal (``server.deps.current_principal``);
- 403: it needs a role, or it changes state (a cookie request without its CSRF header);
- 404: it names a resource in its path;
- 413 and 422: it takes a body (over the size limit; not JSON or not its schema), and
  422 as well for any path or query parameter;
- anything else the route lists in its decorator's ``responses`` (409, 429, ...).

Each 4xx is ``ErrorOut`` (422: ``ValidationErrorOut``), FastAPI's own 422 model (whose
``detail`` is a list) is removed, and integer bounds are made exact again.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from typing import Any, Final

from fastapi import FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.dependencies.utils import get_flat_params
from fastapi.routing import APIRoute

from server.api.errors import ApiRoute, ErrorOut, ValidationErrorOut
from server.api.params import exact_integer_bounds
from server.deps import current_principal, required_roles
from server.security import UNSAFE_METHODS

MEDIA = "application/json"
DESCRIPTIONS: Final[dict[int, str]] = {
    401: "Not logged in: no token, or an unknown, revoked or expired one",
    403: "Forbidden: the role may not do this, or a cookie request lacks its X-CSRF-Token",
    404: "Not found",
    409: "Conflict with the current state",
    413: "Request body over the size limit",
    422: "Invalid request: not JSON, or not the schema (the fields are listed)",
    429: "Too many failed logins: retry after Retry-After seconds",
}


def error_statuses(route: APIRoute, method: str) -> set[int]:
    """The 4xx statuses ``route`` can answer to ``method`` (see the module docstring)."""
    calls = {d.call for d in _dependants(route.dependant) if d.call is not None}
    statuses = {int(code) for code in route.responses if 400 <= int(code) < 500}
    if current_principal in calls:
        statuses.add(401)
        if method in UNSAFE_METHODS or any(required_roles(call) for call in calls):
            statuses.add(403)
    if route.dependant.path_params:
        statuses.add(404)
    if route.body_field is not None:
        statuses |= {413, 422}
    if get_flat_params(route.dependant):  # a path, query, header or cookie parameter
        statuses.add(422)
    return statuses


def _dependants(dependant: Dependant) -> Iterator[Dependant]:
    """Every dependency of ``dependant``, however deep."""
    for sub in dependant.dependencies:
        yield sub
        yield from _dependants(sub)


def document_errors(doc: dict[str, Any], routes: Sequence[ApiRoute]) -> None:
    """Declare each operation's error answers in ``doc`` (in place), with their bodies."""
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for model in (ErrorOut, ValidationErrorOut):
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(schema.pop("$defs", {}))
        schemas[model.__name__] = schema
    for api_route in routes:
        operations = doc["paths"].get(api_route.path_format, {})
        for method in api_route.route.methods or ():
            operation = operations.get(method.lower())
            if operation is None:
                continue  # not in the schema (include_in_schema=False)
            responses = operation.setdefault("responses", {})
            for status in error_statuses(api_route.route, method):
                declared = api_route.route.responses.get(status, {})
                model = ValidationErrorOut if status == 422 else ErrorOut
                entry: dict[str, Any] = {
                    "description": declared.get("description") or DESCRIPTIONS.get(status, ""),
                    "content": {MEDIA: {"schema": {"$ref": _ref(model.__name__)}}},
                }
                if "headers" in declared:
                    entry["headers"] = declared["headers"]
                responses[str(status)] = entry
            operation["responses"] = dict(sorted(responses.items()))
    # FastAPI's own 422 body (``detail`` as a list) is no answer of this API.
    schemas.pop("HTTPValidationError", None)
    if f'"{_ref("ValidationError")}"' not in json.dumps(doc):
        schemas.pop("ValidationError", None)


def _ref(name: str) -> str:
    return f"#/components/schemas/{name}"


def declare_errors(app: FastAPI, routes: Sequence[ApiRoute]) -> None:
    """Make ``app.openapi()`` (and ``/openapi.json``, ``/docs``) declare every error
    answer of ``routes``, with exact integer bounds."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = build()
            document_errors(doc, routes)
            exact_integer_bounds(doc)
        assert app.openapi_schema is not None
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
