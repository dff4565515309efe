from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Connection, Engine, inspect, select, text
from sqlalchemy.sql import ClauseElement

from storage.db import make_engine, make_sessionmaker
from storage.errors import DatabaseNotMigratedError
from storage.migrate import (
    alembic_config,
    current_revision,
    ensure_migrated,
    head_revision,
    upgrade,
)
from storage.models import ApiToken, Base, Step
from storage.recorder import SortieRecorder
from storage.relabels import relabel_step
from storage.users import DEFAULT_TOKEN_LIFETIME, issue_token
from tests.storage.rollouts import record_rollout, synthetic_rollout

# SQLite cannot reflect an index on an expression (uq_users_username_folded, 0006): the
# comparisons below skip it there and say so; on PostgreSQL they compare it.
pytestmark = [
    pytest.mark.filterwarnings("ignore:Skipped unsupported reflection of expression-based index"),
    pytest.mark.filterwarnings("ignore:autogenerate skipping metadata-specified expression-based"),
]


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


def _triggers(conn: Connection) -> list[tuple[str, ...]]:
    if conn.dialect.name == "sqlite":
        sql = "SELECT name, tbl_name, sql FROM sqlite_master WHERE type = 'trigger'"
    else:
        sql = (
            "SELECT tgname, tgrelid::regclass::text, pg_get_triggerdef(oid) FROM pg_trigger"
            " WHERE NOT tgisinternal"
        )
    return sorted(tuple(row) for row in conn.exec_driver_sql(sql))


def _plain(value: object) -> str:
    """A reflected item as comparable text (SQL expressions by their SQL, not their id)."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_plain(v)}" for k, v in sorted(value.items())) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    if isinstance(value, ClauseElement):
        return str(value)
    return repr(value)


def _snapshot(engine: Engine) -> dict[str, Any]:
    """Everything an upgrade could change: tables, columns, keys, indexes, triggers, rows."""
    insp = inspect(engine)
    schema = {
        table: {
            "columns": [
                (c["name"], str(c["type"]), c["nullable"], str(c.get("default")))
                for c in insp.get_columns(table)
            ],
            "pk": insp.get_pk_constraint(table),
            "fks": sorted(_plain(fk) for fk in insp.get_foreign_keys(table)),
            "indexes": sorted(_plain(ix) for ix in insp.get_indexes(table)),
            "uniques": sorted(_plain(u) for u in insp.get_unique_constraints(table)),
            "checks": sorted(_plain(ck) for ck in insp.get_check_constraints(table)),
        }
        for table in sorted(insp.get_table_names())
    }
    with engine.connect() as conn:
        rows = {
            table: sorted(repr(tuple(r)) for r in conn.execute(select(Base.metadata.tables[table])))
            for table in Base.metadata.tables
        }
        return {"schema": schema, "triggers": _triggers(conn), "rows": rows}


def test_upgrade_at_head_changes_neither_schema_nor_data(db_url, engine, session, world):
    sortie = record_rollout(
        SortieRecorder(engine), synthetic_rollout(seed=3, n_steps=6), vehicle_id=world.vehicle_id
    )
    first = session.scalars(select(Step.id).where(Step.sortie_id == sortie)).first()
    assert first is not None
    relabel_step(session, step_id=first, author_id=world.annotator.id, reason="x", label=1.0)
    issue_token(session, user_id=world.admin.id, name="ci")
    session.close()
    before = _snapshot(engine)
    assert all(before["rows"][t] for t in ("steps", "relabels", "api_tokens", "users"))
    assert len(before["triggers"]) >= 4  # UPDATE and DELETE guards on steps and relabels
    assert upgrade(engine) == head_revision()
    ensure_migrated(engine)
    assert _snapshot(engine) == before


def test_tokens_issued_before_0004_expire_like_new_ones(empty_db_url):
    engine = make_engine(empty_db_url)
    created = datetime(2026, 11, 1, 8, 30, tzinfo=UTC)
    try:
        upgrade(engine, "0003")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO users (id, username, role, disabled, created_at)"
                    " VALUES (1, 'old', 'admin', false, :t)"
                ),
                {"t": created},
            )
            conn.execute(
                text(
                    "INSERT INTO api_tokens (id, user_id, name, token_sha256, created_at)"
                    " VALUES (1, 1, 'legacy', :sha, :t)"
                ),
                {"sha": "f" * 64, "t": created},
            )
        upgrade(engine)
        with make_sessionmaker(engine)() as session:
            token = session.get(ApiToken, 1)
            assert token is not None and token.last_used_at is None
            assert token.expires_at == created + DEFAULT_TOKEN_LIFETIME
    finally:
        engine.dispose()


def test_0004_downgrades_and_upgrades_again(db_url):
    engine = make_engine(db_url)
    try:
        cfg = alembic_config(engine)
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.downgrade(cfg, "0003")
        assert current_revision(engine) == "0003"
        with engine.connect() as conn:
            assert not any("delete" in t[0] for t in _triggers(conn))
        assert "sortie_deletion_permits" not in inspect(engine).get_table_names()
        assert upgrade(engine) == head_revision()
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
