"""Assertions on messages people read: the whole message, not a fragment of it."""

from __future__ import annotations

import re
from typing import Any

import pytest


def raises_exactly(error: type[BaseException], message: str) -> Any:
    """``pytest.raises(error)`` whose message must be exactly ``message``."""
    return pytest.raises(error, match=f"^{re.escape(message)}$")
