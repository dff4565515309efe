"""Request bodies are JSON as RFC 8259 defines it: ``NaN``, ``Infinity`` and ``-Infinity``
are refused where they are parsed, so no route, validator or error message ever holds one.

Python's ``json.loads`` accepts those three words by default; a body carrying one used to
reach the validation-error handler, which could not write its 422 (JSON has no NaN) and
answered 500 instead. Every REST route parses its body through ``StrictJSONRoute`` (a
non-JSON body, NaN included, is FastAPI's usual 422 ``json_invalid``) and the WebSocket
parses its messages with ``loads``. Bodies nested past the parser's recursion limit and
bytes that are not UTF-8 are refused the same way (they were a 400 without a reason).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON value (JSON numbers are finite)")


def loads(data: str | bytes) -> Any:
    """Parse one JSON document; ``json.JSONDecodeError`` for anything RFC 8259 refuses."""
    text = data.decode("utf-8") if isinstance(data, bytes) else data
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError:
        raise
    except RecursionError as exc:
        raise json.JSONDecodeError("nested too deeply", text, 0) from exc
    except ValueError as exc:  # a refused constant: say where it was
        raise json.JSONDecodeError(str(exc), text, _constant_position(text)) from exc


def _constant_position(text: str) -> int:
    positions = [i for i in (text.find(w) for w in ("NaN", "Infinity")) if i >= 0]
    return min(positions, default=0)


class StrictJSONRequest(Request):
    """A request whose ``json()`` is ``loads``: the one FastAPI parses bodies with."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            body = await self.body()
            try:
                text = body.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise json.JSONDecodeError("the body is not UTF-8", "", exc.start) from exc
            self._json = loads(text)
        return self._json


class StrictJSONRoute(APIRoute):
    """The route class of every router of the API (``route_class=StrictJSONRoute``)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            return await handler(StrictJSONRequest(request.scope, request.receive))

        return strict_handler
