"""Error answers: the two bodies every refusal has, and the handlers that write them.

Every 4xx is ``ErrorOut`` (``{"detail": "<reason>"}``); a request that fails its schema
is ``ValidationErrorOut``, which adds FastAPI's list of field ``errors``. A method a path
does not have is a 405 whose ``Allow`` lists every method of that path (Starlette names
only the first route that matched it). ``server.api.openapi_errors`` declares, per
operation, which of these answers it gives.
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any

from fastapi import Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path

from server.api.body_limit import body_too_large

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


@dataclass(frozen=True)
class ApiRoute:
    """A REST route with its full path (``/api`` and its router's prefix included)."""

    path: str
    route: APIRoute

    @property
    def path_format(self) -> str:
        """The path as the OpenAPI document writes it (``{id}``, no ``:int``)."""
        return compile_path(self.path)[1]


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
