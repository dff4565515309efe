"""Waiting for something another thread or process does, with a deadline that says what."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest


def wait_for(
    predicate: Callable[[], Any],
    timeout_s: float = 15.0,
    what: str = "condition",
    *,
    interval_s: float = 0.05,
) -> Any:
    """Poll ``predicate`` every ``interval_s`` until it returns something truthy (and return
    that); fail saying what was awaited."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")
