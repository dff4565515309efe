"""The admin's default query settings for new sorties, kept in the data dir.

A sortie created without its own ``queries`` asks with these (``core.queries``: rule,
label budget, minimum gap). They start as ``QuerySettings()`` (rule ``off``: the paper's
literal protocol asks nothing); once an admin sets them (``PUT /api/queries/defaults``)
they are written to ``<data dir>/queries.json`` and hold across restarts. A sortie stores
the settings it flew with in its config, so a later change never rewrites a flown one.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path
from typing import Any, Literal

from core.queries import QuerySettings, QuerySettingsError

log = logging.getLogger(__name__)

FILE_NAME = "queries.json"


class QueryDefaults:
    """The current default ``QuerySettings``; thread-safe, persisted on every change."""

    def __init__(self, data_dir: Path) -> None:
        self.path = data_dir / FILE_NAME
        self._lock = threading.Lock()
        self._settings = self._load() or QuerySettings()

    @property
    def source(self) -> Literal["admin", "built-in"]:
        return "admin" if self.path.exists() else "built-in"

    def get(self) -> QuerySettings:
        return self._settings

    def update(self, changes: dict[str, Any]) -> QuerySettings:
        """Apply ``changes`` (some fields) to the current defaults, validate, persist.

        Raises ``QuerySettingsError`` with the reason; nothing changes then."""
        with self._lock:
            settings = QuerySettings.from_dict({**self._settings.to_dict(), **changes})
            self._write(settings)
            self._settings = settings
            return settings

    def _load(self) -> QuerySettings | None:
        if not self.path.exists():
            return None
        try:
            data = json.loads(self.path.read_text())
            if not isinstance(data, dict):
                raise QuerySettingsError("not a JSON object")
            return QuerySettings.from_dict(data)
        except (OSError, ValueError, TypeError) as exc:
            # A damaged file must not stop the server: say so, ask nothing by default.
            log.error("ignoring %s (%s); new sorties ask no queries by default", self.path, exc)
            return None

    def _write(self, settings: QuerySettings) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".json.tmp")
        with open(tmp, "w") as f:
            json.dump(settings.to_dict(), f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)  # atomic: a crash leaves the old or the new file
