"""Failsafe events (e-stop, link loss, geofence...) and the audit trail of who did what."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from storage.models.base import Base, BigId, UtcDateTime, utcnow


class FailsafeEvent(Base):
    __tablename__ = "failsafe_events"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    sortie_id: Mapped[int | None] = mapped_column(
        ForeignKey("sorties.id", ondelete="RESTRICT"), index=True
    )
    t: Mapped[int | None] = mapped_column(Integer)  # step index when it happened, if any
    kind: Mapped[str] = mapped_column(String(64))
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class AuditEvent(Base):
    __tablename__ = "audit_events"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    actor_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    action: Mapped[str] = mapped_column(String(64), index=True)
    target: Mapped[str | None] = mapped_column(String(128))  # e.g. "checkpoint:12"
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
