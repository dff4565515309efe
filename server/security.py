"""Credentials on the wire: bearer tokens or the session cookie, CSRF, login rate limits.

The session cookie carries an API token (HttpOnly, SameSite=Strict). Requests that
change state and arrive with the cookie must also send ``X-CSRF-Token``, the value of
the readable ``spar_csrf`` cookie: a cross-site page can make the browser send the
cookie but cannot read it, so it cannot forge the header (double submit). The CSRF value
is derived from the token, so it needs no server-side state and dies with the token.
"""

from __future__ import annotations

import hashlib
import hmac
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass(frozen=True)
class RetryLaterError(Exception):
    """Too many failed logins for this name or address; try again after ``seconds``."""

    seconds: int


class LoginLimiter:
    """At most ``max_failures`` failed logins per key (username, client address) per window.

    In memory: a restart forgets, which is fine for slowing guessing down; the audit trail
    keeps every failure for the record.
    """

    def __init__(
        self,
        max_failures: int,
        window_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self._clock = clock
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def check(self, *keys: str) -> None:
        """Raise ``RetryLaterError`` if any key is over its limit."""
        now = self._clock()
        with self._lock:
            for key in keys:
                times = self._prune(key, now)
                if len(times) >= self.max_failures:
                    raise RetryLaterError(max(1, int(times[0] + self.window_s - now) + 1))

    def failed(self, *keys: str) -> None:
        """Count a failed attempt against every key."""
        now = self._clock()
        with self._lock:
            for key in keys:
                self._failures.setdefault(key, deque()).append(now)

    def succeeded(self, username_key: str) -> None:
        """A correct password clears the name's count (not the address's)."""
        with self._lock:
            self._failures.pop(username_key, None)

    def _prune(self, key: str, now: float) -> deque[float]:
        times = self._failures.setdefault(key, deque())
        while times and times[0] <= now - self.window_s:
            times.popleft()
        return times
