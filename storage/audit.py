"""The audit trail and failsafe log: append-only records of who did what and what tripped."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.models import AuditEvent, FailsafeEvent


def record_audit(
    session: Session,
    *,
    action: str,
    actor_id: int | None = None,
    target: str | None = None,
    detail: dict[str, Any] | None = None,
    commit: bool = True,
) -> AuditEvent:
    """Append an audit event (``commit=False`` lets it join the caller's transaction)."""
    event = AuditEvent(action=action, actor_id=actor_id, target=target, detail=detail or {})
    session.add(event)
    if commit:
        session.commit()
    else:
        session.flush()
    return event


def record_failsafe(
    session: Session,
    *,
    kind: str,
    sortie_id: int | None = None,
    t: int | None = None,
    detail: dict[str, Any] | None = None,
) -> FailsafeEvent:
    """Append a failsafe event (e-stop, link loss, decision timeout, geofence...)."""
    event = FailsafeEvent(kind=kind, sortie_id=sortie_id, t=t, detail=detail or {})
    session.add(event)
    session.commit()
    return event


def list_audit(session: Session, *, limit: int = 100) -> Sequence[AuditEvent]:
    """Most recent audit events first."""
    return session.scalars(select(AuditEvent).order_by(AuditEvent.id.desc()).limit(limit)).all()
