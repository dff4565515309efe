"""Policy checkpoints (a lineage tree), their bytes, and the sorties each was trained on."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, BigInteger, ForeignKey, Index, LargeBinary, String, text
from sqlalchemy.orm import Mapped, mapped_column

from storage.models.base import Base, BigId, UtcDateTime, str_enum, utcnow


class CheckpointStatus(StrEnum):
    CANDIDATE = "candidate"
    ACTIVE = "active"
    RETIRED = "retired"


class Checkpoint(Base):
    __tablename__ = "checkpoints"
    __table_args__ = (
        # At most one active checkpoint, enforced by the database itself.
        Index(
            "uq_checkpoints_one_active",
            "status",
            unique=True,
            sqlite_where=text("status = 'active'"),
            postgresql_where=text("status = 'active'"),
        ),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("checkpoints.id", ondelete="RESTRICT"))
    method: Mapped[str] = mapped_column(String(32))
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    # A file the bytes were registered from before migration 0008 ("" when the bytes are
    # in ``checkpoint_blobs``, the only place since; storage.checkpoint_blobs reads both).
    path: Mapped[str] = mapped_column(String(1024))
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[CheckpointStatus] = mapped_column(
        str_enum(CheckpointStatus, "checkpoint_status"), default=CheckpointStatus.CANDIDATE
    )
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    promoted_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    # Migration 0005: the validation gate's report (core.learn.validation_gate), once run.
    gate_report: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class CheckpointBlob(Base):
    """A checkpoint's bytes (the whole sealed file, ``core.model.checkpoint``), migration 0008.

    In the database so a worker or server on any host needs only the database URL. A row
    of its own, so listing the registry never reads ~100-300 KB per checkpoint. BLOB on
    SQLite, BYTEA on PostgreSQL (TOAST-compressed and stored out of line).
    """

    __tablename__ = "checkpoint_blobs"

    checkpoint_id: Mapped[int] = mapped_column(
        ForeignKey("checkpoints.id", ondelete="CASCADE"), primary_key=True
    )
    size: Mapped[int] = mapped_column(BigInteger)  # len(data): the readiness probe's cheap key
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class CheckpointSortie(Base):
    """Training provenance: deleting a sortie listed here is refused."""

    __tablename__ = "checkpoint_sorties"

    checkpoint_id: Mapped[int] = mapped_column(
        ForeignKey("checkpoints.id", ondelete="CASCADE"), primary_key=True
    )
    sortie_id: Mapped[int] = mapped_column(
        ForeignKey("sorties.id", ondelete="RESTRICT"), primary_key=True, index=True
    )
