"""Engines and sessions built from a URL: SQLite (embedded default, WAL) or PostgreSQL.

Durability choice for SQLite: ``journal_mode=WAL`` with ``synchronous=FULL``. In WAL mode
FULL syncs the log on every commit, so a step whose ``record_step`` returned survives a
power cut, not just a crash of the process; NORMAL would be faster but could lose the
last commits on power loss, which is exactly the data this store exists to keep.
Deployments on a slow disk may choose NORMAL (``SPAR_SQLITE_SYNCHRONOUS=NORMAL``,
``StoreSettings.sqlite_synchronous``): a committed step then survives a crash of the
process but not of the machine.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from storage.errors import DatabaseUnreachableError

SqliteSync = Literal["FULL", "NORMAL", "OFF"]
SQLITE_BUSY_TIMEOUT_MS = 10_000


def parse_url(url: str | URL) -> URL:
    """Parse a database URL; ``postgresql://`` means the psycopg 3 driver installed here."""
    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise DatabaseUnreachableError(f"not a database URL: {url!r} ({exc})") from exc
    if parsed.drivername in ("postgresql", "postgres"):
        parsed = parsed.set(drivername="postgresql+psycopg")
    if parsed.get_backend_name() not in ("sqlite", "postgresql"):
        raise DatabaseUnreachableError(
            f"unsupported database {parsed.get_backend_name()!r} in {url!r}:"
            " use sqlite or postgresql"
        )
    return parsed


def make_engine(
    url: str | URL, *, sqlite_synchronous: SqliteSync = "FULL", **kwargs: Any
) -> Engine:
    """An engine for ``url`` with the store's connection settings (see module docstring)."""
    parsed = parse_url(url)
    try:
        if parsed.get_backend_name() == "sqlite":
            return _sqlite_engine(parsed, sqlite_synchronous, **kwargs)
        return create_engine(parsed, pool_pre_ping=True, **kwargs)
    except (ArgumentError, NoSuchModuleError) as exc:
        raise DatabaseUnreachableError(f"cannot use database URL {url!r}: {exc}") from exc


def _sqlite_engine(url: URL, synchronous: SqliteSync, **kwargs: Any) -> Engine:
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, **kwargs)

    @event.listens_for(engine, "connect")
    def _set_pragmas(dbapi_conn: Any, _record: Any) -> None:
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={synchronous}")
        # SQLite does not enforce foreign keys unless asked, per connection.
        cursor.execute("PRAGMA foreign_keys=ON")
        # Concurrent writers wait for the lock instead of failing at once.
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.close()

    return engine


def ping(engine: Engine) -> None:
    """One round trip to the database; raises whatever the driver raises if it fails."""
    with engine.connect() as conn:
        conn.execute(text("SELECT 1"))


def check_connection(engine: Engine) -> None:
    """Open one connection, or raise ``DatabaseUnreachableError`` saying where and why."""
    try:
        ping(engine)
    except OperationalError as exc:
        where = engine.url.render_as_string(hide_password=True)
        reason = str(exc.orig).strip().splitlines()[0] if exc.orig else str(exc)
        raise DatabaseUnreachableError(f"cannot connect to {where}: {reason}") from exc


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Sessions bound to ``engine``; objects stay readable after commit."""
    return sessionmaker(engine, expire_on_commit=False)
