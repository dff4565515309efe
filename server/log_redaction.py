"""Keep API tokens out of the server's logs.

Clients other than browsers may pass their token as ``?token=`` (the WebSocket cannot
carry an ``Authorization`` header from every client), and uvicorn logs each request's
path with its query: the access log for HTTP, its error logger for a WebSocket's
handshake. ``install_token_redaction`` replaces such values with ``[redacted]`` before
any handler sees the record.
"""

from __future__ import annotations

import logging
import re

UVICORN_LOGGERS = ("uvicorn.access", "uvicorn.error")
_TOKEN_IN_QUERY = re.compile(r"(?<=[?&]token=)[^&#\s\"]+")
REDACTED = "[redacted]"


def redact_tokens(text: str) -> str:
    """``text`` with the value of every ``token=`` query parameter replaced."""
    return _TOKEN_IN_QUERY.sub(REDACTED, text)


class RedactTokens(logging.Filter):
    """Redacts ``token=`` values in a record's message and string arguments; the
    arguments keep their shape (uvicorn's access formatter unpacks them)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact_tokens(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact_tokens(a) if isinstance(a, str) else a for a in record.args)
        return True


def install_token_redaction() -> None:
    """Add the filter to uvicorn's loggers (once, however often it is called)."""
    for name in UVICORN_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())
