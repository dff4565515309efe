"""Credentials on the wire: bearer tokens or the session cookie, and CSRF.

The session cookie carries an API token (HttpOnly, SameSite=Strict). Requests that
change state and arrive with the cookie must also send ``X-CSRF-Token``, the value of
the readable ``spar_csrf`` cookie: a cross-site page can make the browser send the
cookie but cannot read it, so it cannot forge the header (double submit). The CSRF value
is derived from the token, so it needs no server-side state and dies with the token.
"""

from __future__ import annotations

import hashlib
import hmac

SESSION_COOKIE = "spar_session"
CSRF_COOKIE = "spar_csrf"
CSRF_HEADER = "X-CSRF-Token"
UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def csrf_for(token: str) -> str:
    """The CSRF value that goes with a session token."""
    return hashlib.sha256(b"spar-csrf:" + token.encode()).hexdigest()[:32]


def csrf_matches(token: str, header_value: str | None) -> bool:
    """Constant-time check of a request's CSRF header against its session token."""
    return header_value is not None and hmac.compare_digest(csrf_for(token), header_value)


def bearer_token(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, if that is what it is."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    return value.strip() or None if scheme.lower() == "bearer" else None
