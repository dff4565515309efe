"""Where the store lives: a data directory and a database URL, both from the environment."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from storage.db import SqliteSync

DATA_DIR_ENV = "SPAR_DATA_DIR"
DATABASE_URL_ENV = "SPAR_DATABASE_URL"
SQLITE_SYNCHRONOUS_ENV = "SPAR_SQLITE_SYNCHRONOUS"
SQLITE_SYNC_LEVELS: tuple[SqliteSync, ...] = ("FULL", "NORMAL")
DEFAULT_DATA_DIR = Path("data")
DB_FILENAME = "spar.db"


def default_sqlite_url(data_dir: Path) -> str:
    """The embedded default: a SQLite file ``spar.db`` inside the data directory."""
    return f"sqlite:///{(data_dir / DB_FILENAME).resolve()}"


@dataclass(frozen=True)
class StoreSettings:
    """Data directory (frames, default SQLite file) and the database URL."""

    data_dir: Path
    database_url: str
    # FULL (default): a committed step survives a power cut. NORMAL: survives a crash of
    # the process, not of the machine; several times faster on slow or busy disks.
    sqlite_synchronous: SqliteSync = "FULL"

    @property
    def frames_dir(self) -> Path:
        return self.data_dir / "frames"

    @classmethod
    def from_env(
        cls,
        environ: Mapping[str, str] | None = None,
        *,
        data_dir: Path | str | None = None,
        database_url: str | None = None,
    ) -> StoreSettings:
        """Explicit arguments win, then ``SPAR_DATA_DIR`` / ``SPAR_DATABASE_URL`` /
        ``SPAR_SQLITE_SYNCHRONOUS``, then defaults."""
        env = os.environ if environ is None else environ
        resolved_dir = Path(data_dir or env.get(DATA_DIR_ENV) or DEFAULT_DATA_DIR)
        url = database_url or env.get(DATABASE_URL_ENV) or default_sqlite_url(resolved_dir)
        sync = env.get(SQLITE_SYNCHRONOUS_ENV, "FULL").upper()
        if sync not in SQLITE_SYNC_LEVELS:
            raise ValueError(f"{SQLITE_SYNCHRONOUS_ENV} must be FULL or NORMAL, got {sync!r}")
        return cls(data_dir=resolved_dir, database_url=url, sqlite_synchronous=sync)
