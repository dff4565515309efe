"""Error answers: their two bodies, the handlers that write them, and the OpenAPI entries
that declare them, operation by operation.

Every 4xx is ``ErrorOut`` (``{"detail": "<reason>"}``); a request that fails its schema
is ``ValidationErrorOut``, which adds FastAPI's list of field ``errors``. Which statuses
an operation can answer follows from what the route depends on, so a new route is
documented without a list to keep up to date:

- 401: it needs a principal (``server.deps.current_principal``);
- 403: it needs a role, or it changes state (a cookie request without its CSRF header);
- 404: it names a resource in its path;
- 413 and 422: it takes a body (over the size limit; not JSON or not its schema), and
  422 as well for any path or query parameter;
- anything else the route lists in its decorator's ``responses`` (409, 429, ...).

A method a path does not have is a 405 whose ``Allow`` lists every method of that path
(Starlette names only the first route that matched the path).
"""

from __future__ import annotations

import json
import math
from collections.abc import Awaitable, Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final

from fastapi import FastAPI, Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.dependencies.utils import get_flat_params
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.api.params import exact_integer_bounds
from server.deps import current_principal, required_roles
from server.security import UNSAFE_METHODS

MEDIA = "application/json"
NO_BODY_STATUSES = frozenset({204, 304})


class ErrorOut(BaseModel):
    """Every refusal (4xx): why, in words a person can act on."""

    detail: str


class FieldError(BaseModel):
    """One field a request got wrong (FastAPI's validation error, as JSON)."""

    type: str
    loc: list[str | int]
    msg: str
    input: Any = None
    ctx: dict[str, Any] | None = None


class ValidationErrorOut(ErrorOut):
    """A 422: ``detail`` joins the reasons; ``errors`` lists them per field when the
    request failed its schema (a route's own 422, e.g. an unknown sortie id in a body,
    has ``detail`` only)."""

    errors: list[FieldError] | None = None


DESCRIPTIONS: Final[dict[int, str]] = {
    400: "Bad request",
    401: "Not logged in: no token, or an unknown, revoked or expired one",
    403: "Forbidden: the role may not do this, or a cookie request lacks its X-CSRF-Token",
    404: "Not found",
    409: "Conflict with the current state",
    413: "Request body over the size limit",
    422: "Invalid request: not JSON, or not the schema (the fields are listed)",
    429: "Too many failed logins: retry after Retry-After seconds",
}


@dataclass(frozen=True)
class ApiRoute:
    """A REST route with its full path (``/api`` and its router's prefix included)."""

    path: str
    route: APIRoute

    @property
    def path_format(self) -> str:
        """The path as the OpenAPI document writes it (``{id}``, no ``:int``)."""
        return compile_path(self.path)[1]


# ------------------------------------------------------------------ the handlers
def validation_error_response(exc: RequestValidationError) -> JSONResponse:
    """The 422 of a request that failed its schema: the reasons joined, and the list."""
    errors = [_finite(e) for e in exc.errors()]
    reason = "; ".join(_reason(e) for e in errors)
    return JSONResponse({"detail": reason or "invalid request", "errors": errors}, 422)


def _reason(error: dict[str, Any]) -> str:
    """``body.label: Input should be ...``; a body that is not JSON says why it is not."""
    where = ".".join(str(p) for p in error.get("loc", ()))
    why = (error.get("ctx") or {}).get("error")
    if error.get("type") == "json_invalid" and isinstance(why, str):
        return f"{where}: invalid JSON: {why}"
    return f"{where}: {error.get('msg')}"


def _finite(value: Any) -> Any:
    """``value`` as strict JSON: a non-finite float becomes its name, anything else that
    JSON cannot hold its ``str``. Errors echo the input, and no input may make the 422
    itself fail to be written (a 500 before)."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, str | int | float):
        return value
    return str(value)


def body_too_large(max_body_bytes: int) -> str:
    """The reason of a 413."""
    return f"request body over {max_body_bytes} bytes (SPAR_MAX_BODY_BYTES): refused unparsed"


class BodyLimit:
    """ASGI middleware: no request body over ``max_body_bytes`` is read. One that says
    its size (``Content-Length``) is answered 413 at once, unread; one that does not (a
    chunked body) is cut off with a 413 when its bytes pass the limit, before a route or
    the JSON parser has seen it whole."""

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length", "")
        if declared.isdigit() and int(declared) > self.max_body_bytes:
            response = JSONResponse(
                {"detail": body_too_large(self.max_body_bytes)},
                413,
                headers={"Connection": "close"},  # the unread body ends the connection
            )
            await response(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_body_bytes:
                    # Raised where the route reads its body: FastAPI passes an
                    # HTTPException on, and the handler below writes the 413.
                    raise StarletteHTTPException(413, headers={"Connection": "close"})
            return message

        await self.app(scope, counted, send)


class MethodTable:
    """Which methods each API path has, for the ``Allow`` header of a 405."""

    def __init__(self, routes: Sequence[ApiRoute]) -> None:
        self._routes = [(compile_path(r.path)[0], frozenset(r.route.methods or ())) for r in routes]

    def allowed(self, path: str) -> list[str]:
        """Every method some route of ``path`` answers, sorted."""
        methods: set[str] = set()
        for regex, route_methods in self._routes:
            if regex.match(path):
                methods |= route_methods
        return sorted(methods)


def http_error_handler(
    table: MethodTable, max_body_bytes: int
) -> Callable[[Request, Exception], Awaitable[Response]]:
    """The handler of ``HTTPException``: ``ErrorOut`` bodies; a 405 says which methods
    the path has, a 413 what the limit is."""

    async def handle(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, StarletteHTTPException)
        headers = dict(exc.headers or {})
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 405:
            allow = table.allowed(request.scope["path"])
            headers["Allow"] = ", ".join(allow)
            detail = f"{request.method} is not a method of this path (it has {', '.join(allow)})"
        elif exc.status_code == 413:
            detail = body_too_large(max_body_bytes)
        if exc.status_code in NO_BODY_STATUSES:
            return Response(status_code=exc.status_code, headers=headers)
        return JSONResponse({"detail": detail}, exc.status_code, headers=headers)

    return handle


# ------------------------------------------------------------ the OpenAPI entries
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
                    "description": declared.get("description") or DESCRIPTIONS[status],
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


def install_error_handling(
    app: FastAPI, routes: Sequence[ApiRoute], *, max_body_bytes: int
) -> None:
    """Register the handlers and the body limit, and make
    ``app.openapi()`` declare every error answer (and the exact integer bounds)."""
    app.add_middleware(BodyLimit, max_body_bytes=max_body_bytes)
    table = MethodTable(routes)
    app.add_exception_handler(StarletteHTTPException, http_error_handler(table, max_body_bytes))

    async def invalid_request(_request: Request, exc: Exception) -> Response:
        assert isinstance(exc, RequestValidationError)
        return validation_error_response(exc)

    app.add_exception_handler(RequestValidationError, invalid_request)
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = build()
            document_errors(doc, routes)
            exact_integer_bounds(doc)
        assert app.openapi_schema is not None
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
