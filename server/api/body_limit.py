"""No request body over ``SPAR_MAX_BODY_BYTES`` is read, let alone parsed.

The largest legitimate bodies take less than half of the default 64 KiB
(tests/server/test_request_bodies.py builds them); an unauthenticated login used to
parse 100 MB of JSON before this.
"""

from __future__ import annotations

from fastapi.responses import JSONResponse
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send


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
                    # HTTPException on; server.api.errors writes the 413.
                    raise StarletteHTTPException(413, headers={"Connection": "close"})
            return message

        await self.app(scope, counted, send)
