from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from storage.db import make_engine
from storage.errors import DatabaseNotMigratedError
from storage.migrate import current_revision, ensure_migrated, head_revision, upgrade
from storage.models import Base


def test_upgrade_from_empty_creates_the_schema_of_the_models(empty_db_url):
    engine = make_engine(empty_db_url)
    try:
        assert current_revision(engine) is None
        assert upgrade(engine) == head_revision()
        tables = set(inspect(engine).get_table_names())
        assert set(Base.metadata.tables) <= tables
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            assert compare_metadata(ctx, Base.metadata) == []
    finally:
        engine.dispose()


def test_upgrade_twice_is_a_no_op(db_url):
    engine = make_engine(db_url)
    try:
        assert upgrade(engine) == head_revision()
        ensure_migrated(engine)
    finally:
        engine.dispose()


def test_unmigrated_database_is_refused_with_what_to_run(empty_db_url):
    engine = make_engine(empty_db_url)
    try:
        with pytest.raises(DatabaseNotMigratedError, match="run `spar db upgrade`") as info:
            ensure_migrated(engine)
        assert "at revision empty" in str(info.value)
        assert head_revision() in str(info.value)
    finally:
        engine.dispose()


def test_sqlite_connections_are_wal_durable_and_enforce_foreign_keys(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'x' / 'spar.db'}")
    try:
        with engine.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
            assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
            busy_ms = conn.exec_driver_sql("PRAGMA busy_timeout").scalar()
            assert busy_ms is not None and busy_ms > 0
    finally:
        engine.dispose()
