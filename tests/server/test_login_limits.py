"""The login limiter's three counts (a name from an address, a name, an address), the
logins it remembers, its sliding window and its bounded memory, on a clock of its own
(tests/server/test_shared_address_logins.py checks the same rules over HTTP)."""

from __future__ import annotations

import pytest

from server.login_limits import MAX_COUNTERS, LoginLimiter, LoginLimits, RetryLaterError


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _limiter(**limits: float) -> tuple[LoginLimiter, Clock]:
    clock = Clock()
    values = {"per_pair": 3, "per_name": 5, "per_address": 6, "window_s": 60.0} | limits
    return LoginLimiter(LoginLimits(**values), clock), clock  # type: ignore[arg-type]


def _allowed(limiter: LoginLimiter, name: str, address: str) -> bool:
    try:
        limiter.check(name, address)
    except RetryLaterError:
        return False
    return True


def test_one_names_failures_lock_that_name_there_and_no_other():
    limiter, _clock = _limiter()
    for _ in range(3):
        limiter.failed("mallory", "10.0.0.1")
    assert not _allowed(limiter, "mallory", "10.0.0.1")
    assert not _allowed(limiter, "MALLORY", "10.0.0.1")  # one name whatever the case
    assert _allowed(limiter, "olga", "10.0.0.1")  # the same address, another name
    assert _allowed(limiter, "mallory", "10.0.0.2")  # the same name, another address


def test_a_sprayer_is_stopped_but_people_who_logged_in_there_before_are_not():
    limiter, _clock = _limiter()
    limiter.succeeded("olga", "10.0.0.1")  # olga works from this (shared) address
    for n in range(6):
        limiter.failed(f"guess{n}", "10.0.0.1")
    assert not _allowed(limiter, "someone-new", "10.0.0.1")  # the address is over its 6
    assert _allowed(limiter, "olga", "10.0.0.1")
    assert _allowed(limiter, "anna", "10.0.0.9")  # elsewhere, nothing changed


def test_a_name_guessed_from_many_addresses_is_locked_except_where_it_logs_in():
    limiter, _clock = _limiter()
    limiter.succeeded("admin", "192.168.1.5")
    for n in range(5):
        limiter.failed("admin", f"203.0.113.{n}")
    assert not _allowed(limiter, "admin", "203.0.113.99")
    assert _allowed(limiter, "admin", "192.168.1.5")  # the admin's own desk


def test_the_window_slides_and_retry_after_says_when():
    limiter, clock = _limiter()
    for _ in range(3):
        limiter.failed("mallory", "10.0.0.1")
        clock.now += 10
    with pytest.raises(RetryLaterError) as info:
        limiter.check("mallory", "10.0.0.1")
    assert info.value.seconds == 30  # the first failure leaves the 60 s window in 30 s
    clock.now += 30
    assert _allowed(limiter, "mallory", "10.0.0.1")


def test_a_success_clears_its_pair_but_not_what_others_failed():
    limiter, _clock = _limiter()
    for _ in range(2):
        limiter.failed("olga", "10.0.0.1")
    limiter.succeeded("olga", "10.0.0.1")
    for _ in range(2):
        limiter.failed("olga", "10.0.0.1")
    assert _allowed(limiter, "olga", "10.0.0.1")  # 2 since the success, not 4


def test_attacker_chosen_names_cannot_grow_the_tables_without_bound():
    limiter, _clock = _limiter(per_address=10**9)
    for n in range(MAX_COUNTERS + 10):
        limiter.failed(f"n{n}", "10.0.0.1")
    assert len(limiter._failures) == MAX_COUNTERS
