"""Schema migrations (Alembic, scripts shipped inside the package) and the start-up check."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine
from sqlalchemy.exc import OperationalError

from storage.db import check_connection, make_engine
from storage.errors import DatabaseNotMigratedError, DatabaseUnreachableError

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def alembic_config(engine: Engine | None = None) -> Config:
    """An Alembic config pointing at the packaged scripts (no alembic.ini needed)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    if engine is not None:
        cfg.set_main_option(
            "sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%")
        )
    return cfg


def head_revision() -> str:
    """The revision this code needs."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    if head is None:
        raise RuntimeError(f"no migration scripts found in {MIGRATIONS_DIR}")
    return head


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at; None for an empty (never migrated) database."""
    check_connection(engine)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    except OperationalError as exc:
        raise DatabaseUnreachableError(f"cannot read schema revision: {exc.orig}") from exc


def upgrade(engine: Engine, revision: str = "head", *, data_dir: Path | None = None) -> str:
    """Migrate the database up to ``revision`` (default: head); returns the new revision.

    ``data_dir``: where pre-0008 checkpoint files are looked for (migration 0008 copies
    them into the database); default ``SPAR_DATA_DIR``, else ``data``.
    """
    check_connection(engine)
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        cfg.attributes["data_dir"] = data_dir
        command.upgrade(cfg, revision)
    new = current_revision(engine)
    return new or ""


def ensure_migrated(engine: Engine) -> None:
    """Refuse to run on a database that is not at the head revision, saying what to run."""
    current = current_revision(engine)
    needed = head_revision()
    if current != needed:
        where = engine.url.render_as_string(hide_password=True)
        state = "empty" if current is None else current
        raise DatabaseNotMigratedError(
            f"database at {where} is not migrated (at revision {state}, need {needed}): "
            "run `spar db upgrade`"
        )


def open_migrated_engine(url: str, **engine_kwargs: Any) -> Engine:
    """The start-up path of the server and worker: an engine, refused unless at head."""
    engine = make_engine(url, **engine_kwargs)
    try:
        ensure_migrated(engine)
    except Exception:
        engine.dispose()
        raise
    return engine
