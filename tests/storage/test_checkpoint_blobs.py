"""Checkpoints' bytes in the database (migration 0008): stored with the row, checked on every
read, corrupted ones refused; pre-0008 file-backed rows copied by the migration or adopted on
their first read; down and up again without losing one. SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import os
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command
from sqlalchemy import inspect, select, update
from sqlalchemy.orm import Session

from storage.checkpoint_blobs import (
    MAGIC,
    CorruptCheckpointError,
    read_checkpoint_bytes,
    stored_bytes,
    stored_size,
)
from storage.checkpoints import discard_candidate, get_checkpoint, register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.errors import InvalidRecordError
from storage.migrate import alembic_config, current_revision, head_revision, upgrade
from storage.models import CheckpointBlob

pytestmark = [
    pytest.mark.filterwarnings("ignore:Skipped unsupported reflection of expression-based index"),
]


def sealed(body: bytes) -> tuple[bytes, str]:
    """Bytes in the checkpoint format (core.model.checkpoint's seal) and their sha256."""
    digest = hashlib.sha256(body).hexdigest()
    return MAGIC + digest.encode() + b"\n" + body, digest


def register(session: Session, body: bytes):
    data, sha = sealed(body)
    return register_candidate(session, method="spar-h", config={}, sha256=sha, data=data), data


def corrupt(session: Session, checkpoint_id: int, data: bytes) -> None:
    session.execute(
        update(CheckpointBlob)
        .where(CheckpointBlob.checkpoint_id == checkpoint_id)
        .values(data=data, size=len(data))
    )
    session.commit()


def test_a_checkpoint_is_stored_with_its_row_and_read_back_checked(session, engine):
    body = os.urandom(300_000)  # the size of a real checkpoint (~100-300 KB)
    row, data = register(session, body)
    assert row.path == ""
    assert stored_size(session, row.id) == len(data)
    assert read_checkpoint_bytes(session, get_checkpoint(session, row.id)) == data
    column = {c["name"]: c for c in inspect(engine).get_columns("checkpoint_blobs")}["data"]
    expected = {"sqlite": "BLOB", "postgresql": "BYTEA"}[engine.dialect.name]
    assert str(column["type"]) == expected


def test_bytes_that_are_not_the_registered_sha256_are_refused_and_nothing_is_stored(session):
    data, _ = sealed(b"weights")
    with pytest.raises(InvalidRecordError, match="the registry holds"):
        register_candidate(session, method="x", config={}, sha256="ab" * 32, data=data)
    torn, sha = sealed(b"weights")
    with pytest.raises(InvalidRecordError, match="modified or truncated"):
        register_candidate(session, method="x", config={}, sha256=sha, data=torn[:-2])
    with pytest.raises(InvalidRecordError, match="with its bytes"):
        register_candidate(session, method="x", config={}, sha256=sha)
    assert session.scalar(select(sa.func.count()).select_from(CheckpointBlob)) == 0


@pytest.mark.parametrize("damage", ["flipped", "truncated", "another checkpoint's"])
def test_a_corrupted_blob_refuses_to_load_with_a_clear_error(session, damage):
    row, data = register(session, b"w" * 5000)
    other, _ = sealed(b"other weights")
    changed = {
        "flipped": data[:-10] + bytes([data[-10] ^ 0xFF]) + data[-9:],
        "truncated": data[: len(data) // 2],
        "another checkpoint's": other,
    }[damage]
    corrupt(session, row.id, changed)
    expected = "the registry holds" if damage == "another checkpoint's" else "modified or truncated"
    with pytest.raises(CorruptCheckpointError, match=f"^checkpoint {row.id}: .*{expected}"):
        read_checkpoint_bytes(session, get_checkpoint(session, row.id))
    corrupt(session, row.id, data)  # repaired: loads again
    assert read_checkpoint_bytes(session, get_checkpoint(session, row.id)) == data


def test_a_file_backed_row_is_read_checked_and_adopted_into_the_database(session, tmp_path):
    data, sha = sealed(b"legacy weights")
    (tmp_path / "checkpoints").mkdir()
    file = tmp_path / "checkpoints" / "old.pt"
    file.write_bytes(data)
    row = register_candidate(session, method="x", config={}, sha256=sha, path="checkpoints/old.pt")
    assert stored_bytes(session, row.id) is None
    assert read_checkpoint_bytes(session, row, data_dir=tmp_path) == data  # data-dir relative
    assert stored_bytes(session, row.id) == data  # adopted
    file.unlink()
    assert read_checkpoint_bytes(session, get_checkpoint(session, row.id)) == data


def test_a_file_backed_row_without_its_file_or_with_a_bad_one_is_refused(session, tmp_path):
    data, sha = sealed(b"legacy weights")
    gone = register_candidate(
        session, method="x", config={}, sha256=sha, path=str(tmp_path / "gone.pt")
    )
    with pytest.raises(CorruptCheckpointError, match=r"gone\.pt cannot be read here"):
        read_checkpoint_bytes(session, gone)
    bad_file = tmp_path / "bad.pt"
    bad_file.write_bytes(data[:-1])
    _, sha2 = sealed(b"more legacy weights")
    bad = register_candidate(session, method="x", config={}, sha256=sha2, path=str(bad_file))
    with pytest.raises(CorruptCheckpointError, match=f"checkpoint {bad.id}: file .*bad.pt"):
        read_checkpoint_bytes(session, bad)
    assert stored_bytes(session, bad.id) is None  # never adopted


def test_discarding_a_candidate_deletes_its_bytes(session):
    row, _ = register(session, b"to be discarded")
    discard_candidate(session, row.id, reason="test")
    assert session.scalar(select(sa.func.count()).select_from(CheckpointBlob)) == 0


# ------------------------------------------------------------------------- migration 0008

checkpoints = sa.table(
    "checkpoints",
    sa.column("id", sa.Integer()),
    sa.column("method", sa.String()),
    sa.column("config", sa.JSON()),
    sa.column("sha256", sa.String()),
    sa.column("path", sa.String()),
    sa.column("metrics", sa.JSON()),
    sa.column("status", sa.String()),
    sa.column("created_at", sa.DateTime(timezone=True)),
)


def _old_row(conn: sa.Connection, checkpoint_id: int, sha: str, path: str) -> None:
    """A pre-0008 row; ids come from the table's own sequence (asserted: 1, 2, ...)."""
    inserted = conn.execute(
        checkpoints.insert()
        .values(
            method="spar-h",
            config={},
            sha256=sha,
            path=path,
            metrics={},
            status="candidate",
            created_at=datetime(2026, 12, 1, tzinfo=UTC),
        )
        .returning(checkpoints.c.id)
    )
    assert inserted.scalar_one() == checkpoint_id


def _downgrade(engine: sa.Engine, revision: str, data_dir: Path) -> None:
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        cfg.attributes["data_dir"] = data_dir
        command.downgrade(cfg, revision)


def test_0008_copies_old_files_in_keeps_unreadable_ones_and_downgrades_without_loss(
    empty_db_url, tmp_path
):
    data_dir = tmp_path / "data"
    (data_dir / "checkpoints").mkdir(parents=True)
    absolute, sha_a = sealed(b"absolute")
    relative, sha_r = sealed(b"relative")
    _, sha_m = sealed(b"missing")
    torn, sha_t = sealed(b"torn")
    (tmp_path / "abs.pt").write_bytes(absolute)
    (data_dir / "checkpoints" / "rel.pt").write_bytes(relative)
    (data_dir / "checkpoints" / "torn.pt").write_bytes(torn[:-3])
    engine = make_engine(empty_db_url)
    try:
        upgrade(engine, "0006")
        with engine.begin() as conn:
            _old_row(conn, 1, sha_a, str(tmp_path / "abs.pt"))
            _old_row(conn, 2, sha_r, "checkpoints/rel.pt")
            _old_row(conn, 3, sha_m, str(tmp_path / "elsewhere.pt"))
            _old_row(conn, 4, sha_t, "checkpoints/torn.pt")
        assert upgrade(engine, data_dir=data_dir) == head_revision()
        sessions = make_sessionmaker(engine)
        with sessions() as s:
            assert stored_bytes(s, 1) == absolute and stored_bytes(s, 2) == relative
            assert stored_bytes(s, 3) is None and stored_bytes(s, 4) is None  # file-backed
            assert read_checkpoint_bytes(s, get_checkpoint(s, 2)) == relative
            with pytest.raises(CorruptCheckpointError, match=r"elsewhere\.pt cannot be read"):
                read_checkpoint_bytes(s, get_checkpoint(s, 3))
            new, _ = register(s, b"registered after 0008")
            new_id, new_data, new_sha = new.id, stored_bytes(s, new.id), new.sha256
        (tmp_path / "abs.pt").unlink()  # copied: the old file is not needed any more
        down_dir = tmp_path / "down"
        _downgrade(engine, "0006", down_dir)
        assert current_revision(engine) == "0006"
        assert "checkpoint_blobs" not in inspect(engine).get_table_names()
        with engine.connect() as conn:
            paths = dict(conn.execute(select(checkpoints.c.id, checkpoints.c.path)).all())
        written = down_dir / "checkpoints" / f"{new_sha}.pt"
        assert paths[new_id] == str(written.resolve()) and written.read_bytes() == new_data
        assert paths[2] == "checkpoints/rel.pt"  # file-backed rows keep their paths
        assert upgrade(engine, data_dir=data_dir) == head_revision()
        with sessions() as s:
            assert stored_bytes(s, new_id) == new_data  # back in the database
            assert read_checkpoint_bytes(s, get_checkpoint(s, new_id)) == new_data
    finally:
        engine.dispose()
