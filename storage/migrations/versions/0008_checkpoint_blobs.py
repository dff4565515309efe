"""Checkpoints' bytes in the database (``checkpoint_blobs``): no host needs a shared disk.

Before this revision a checkpoint row named a file under some data directory, so a worker
on another host needed the same directory mounted. Upgrade creates the table and copies
into it every registered file this host can read and that hashes to its row's sha256
(paths resolved as the server did: absolute; else inside the data directory; else from the
working directory). A row whose file is not here keeps its path and is adopted by the
first server or worker that reads it (``storage.checkpoint_blobs``); each is logged.

Downgrade writes every checkpoint that exists only in the database to
``<data dir>/checkpoints/<sha256>.pt`` and points its row there before dropping the
table, so no checkpoint is lost. The data directory: the one ``storage.migrate.upgrade``
was given, else ``SPAR_DATA_DIR``, else ``data``.

Revision ID: 0008
Revises: 0007
"""

import hashlib
import logging
import os
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | Sequence[str] | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

log = logging.getLogger("alembic.runtime.migration")
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
MAGIC = b"SPAR-CKPT 1\n"

checkpoints = sa.table(
    "checkpoints",
    sa.column("id", BigId),
    sa.column("sha256", sa.String(64)),
    sa.column("path", sa.String(1024)),
)
blobs = sa.table(
    "checkpoint_blobs",
    sa.column("checkpoint_id", BigId),
    sa.column("size", sa.BigInteger()),
    sa.column("data", sa.LargeBinary()),
    sa.column("created_at", sa.DateTime(timezone=True)),
)


def _data_dir() -> Path:
    config = op.get_context().config
    given = config.attributes.get("data_dir") if config is not None else None
    return Path(given or os.environ.get("SPAR_DATA_DIR") or "data")


def _sealed(data: bytes) -> str | None:
    """The sha256 of the payload when the seal holds (core.model.checkpoint's format)."""
    if not data.startswith(MAGIC):
        return None
    head, _, body = data[len(MAGIC) :].partition(b"\n")
    actual = hashlib.sha256(body).hexdigest()
    return actual if head.decode(errors="replace") == actual else None


def _resolve(stored: str, data_dir: Path) -> Path:
    path = Path(stored)
    if path.is_absolute() or not (data_dir / path).exists():
        return path
    return data_dir / path


def upgrade() -> None:
    """Create checkpoint_blobs and copy in every registered file found here."""
    op.create_table(
        "checkpoint_blobs",
        sa.Column("checkpoint_id", BigId, nullable=False),
        sa.Column("size", sa.BigInteger(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["checkpoint_id"], ["checkpoints.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("checkpoint_id"),
    )
    conn = op.get_bind()
    data_dir = _data_dir()
    rows = conn.execute(sa.select(checkpoints.c.id, checkpoints.c.sha256, checkpoints.c.path))
    for checkpoint_id, sha256, stored in rows.all():
        path = _resolve(stored, data_dir)
        try:
            data = path.read_bytes()
        except OSError as exc:
            log.warning(
                "checkpoint %d: %s not readable here (%s): it stays file-backed until a"
                " server or worker that can read it adopts it",
                checkpoint_id,
                path,
                exc.strerror,
            )
            continue
        if _sealed(data) != sha256:
            log.warning(
                "checkpoint %d: %s does not hash to the registry's sha256: not copied (loading"
                " it will refuse it)",
                checkpoint_id,
                path,
            )
            continue
        conn.execute(
            blobs.insert().values(
                checkpoint_id=checkpoint_id,
                size=len(data),
                data=data,
                created_at=datetime.now(UTC),
            )
        )
        log.info("checkpoint %d: %s copied into the database", checkpoint_id, path)


def downgrade() -> None:
    """Write database-only checkpoints to files and point their rows there; drop the table."""
    conn = op.get_bind()
    target_dir = _data_dir() / "checkpoints"
    stmt = (
        sa.select(checkpoints.c.id, checkpoints.c.sha256, blobs.c.data)
        .join(blobs, blobs.c.checkpoint_id == checkpoints.c.id)
        .where(checkpoints.c.path == "")
    )
    for checkpoint_id, sha256, data in conn.execute(stmt).all():
        target_dir.mkdir(parents=True, exist_ok=True)
        target = target_dir / f"{sha256}.pt"
        tmp = target.with_name(target.name + ".tmp")
        with open(tmp, "wb") as f:
            f.write(bytes(data))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        conn.execute(
            checkpoints.update()
            .where(checkpoints.c.id == checkpoint_id)
            .values(path=str(target.resolve()))
        )
        log.info("checkpoint %d: written to %s", checkpoint_id, target)
    op.drop_table("checkpoint_blobs")
