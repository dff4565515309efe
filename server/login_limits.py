"""How many failed logins the console takes before it stops trying passwords, and for whom.

Failures are counted over a sliding window at three grains, each with its own limit:

- one name from one address (``per_pair``, 5): guessing one account from one place;
- one name from any address (``per_name``, 20): guessing one account from many places;
- one address for any name (``per_address``, 50): one place trying many accounts.

A login over a limit is refused (429 with ``Retry-After``) before its password is even
hashed. The two broad counts spare a name that has logged in successfully from that
address within ``remember_s``: people behind one shared address (an office's NAT, the
proxy in front of the console) keep logging in while someone else there fails, and a
guesser elsewhere cannot lock them out by failing with their name. The pair count always
applies: five wrong passwords for ``olga`` from one address stop ``olga`` from there.

Names are counted case-folded (``ADMIN`` is ``admin``, as the store sees it). The address
is the TCP peer: ``X-Forwarded-For`` counts only from a proxy named in
``SPAR_TRUSTED_PROXIES`` (server.app), so a client cannot pick its own address.

In memory: a restart forgets (the audit trail keeps every failure). Attackers choose the
names and addresses, so the tables are bounded: at most ``MAX_COUNTERS`` counters and
``MAX_KNOWN`` remembered logins, the least recently touched dropped first.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass

MAX_COUNTERS = 100_000
MAX_KNOWN = 10_000
REMEMBER_S = 30 * 24 * 3600.0  # as long as an API token lives (storage.users)


@dataclass(frozen=True)
class RetryLaterError(Exception):
    """Too many failed logins for this name or address; try again after ``seconds``."""

    seconds: int


@dataclass(frozen=True)
class LoginLimits:
    """The three limits (failures per ``window_s``) and how long a login is remembered."""

    per_pair: int = 5
    per_name: int = 20
    per_address: int = 50
    window_s: float = 300.0
    remember_s: float = REMEMBER_S


class LoginLimiter:
    """Failed logins per (name, address), per name and per address (see the module)."""

    def __init__(self, limits: LoginLimits, clock: Callable[[], float] = time.monotonic) -> None:
        self.limits = limits
        self._clock = clock
        # key -> the times of its latest failures (at most its limit of them), oldest first
        self._failures: OrderedDict[tuple[str, ...], deque[float]] = OrderedDict()
        self._known: OrderedDict[tuple[str, str], float] = OrderedDict()  # -> last login
        self._lock = threading.Lock()

    def check(self, name: str, address: str) -> None:
        """Raise ``RetryLaterError`` when a login as ``name`` from ``address`` must wait."""
        now = self._clock()
        with self._lock:
            waits = [
                times[0] + self.limits.window_s - now
                for key, limit in self._counters(name, address, now)
                if len(times := self._recent(key, now)) >= limit
            ]
        if waits:
            raise RetryLaterError(max(1, math.ceil(max(waits))))

    def failed(self, name: str, address: str) -> None:
        """Count a failed login against the pair, the name and the address."""
        now = self._clock()
        with self._lock:
            for key, limit in self._all_counters(name, address):
                times = self._failures.get(key)
                if times is None:
                    times = self._failures[key] = deque(maxlen=limit)
                times.append(now)
                self._failures.move_to_end(key)
            while len(self._failures) > MAX_COUNTERS:
                self._failures.popitem(last=False)

    def succeeded(self, name: str, address: str) -> None:
        """A correct password: the pair's count is cleared and the pair remembered (the
        name's and the address's counts stay, they are other people's failures too)."""
        pair = (_fold(name), address)
        with self._lock:
            self._failures.pop(("pair", *pair), None)
            self._known[pair] = self._clock()
            self._known.move_to_end(pair)
            while len(self._known) > MAX_KNOWN:
                self._known.popitem(last=False)

    def _all_counters(self, name: str, address: str) -> list[tuple[tuple[str, ...], int]]:
        folded = _fold(name)
        return [
            (("pair", folded, address), self.limits.per_pair),
            (("name", folded), self.limits.per_name),
            (("address", address), self.limits.per_address),
        ]

    def _counters(self, name: str, address: str, now: float) -> list[tuple[tuple[str, ...], int]]:
        """The counters that can refuse this login: all three, or only the pair's for a
        name that has logged in from this address lately."""
        counters = self._all_counters(name, address)
        last_login = self._known.get((_fold(name), address))
        if last_login is not None and now - last_login < self.limits.remember_s:
            return counters[:1]
        return counters

    def _recent(self, key: tuple[str, ...], now: float) -> deque[float]:
        times = self._failures.get(key, deque())
        while times and times[0] <= now - self.limits.window_s:
            times.popleft()
        return times


def _fold(name: str) -> str:
    return name.lower()
