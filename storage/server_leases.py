"""Which console server owns which live sortie: server leases and the reaping of orphans.

A server registers itself (``register_server``) and renews its lease from a heartbeat
(``renew_server``). A renewal succeeds only while the lease still holds: once it has run
out, other servers may already have ended the sortie(s) it flew, so a late heartbeat must
not bring it back to life; the server learns it has lost them and stops them itself.

``reap_orphaned_sorties`` ends every open sortie whose owner's lease ran out (or that has
no owner and is older than a grace period: a sortie from before ownership, or one whose
server died between creating the row and claiming it). The ending is a single
conditional UPDATE, so two servers reaping at once end each sortie once. An ended
sortie refuses further steps (``storage.recorder``), so a server that comes back after
its lease ran out cannot record, and so cannot fly, what it owned.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import CursorResult, Executable, and_, exists, or_, select, update
from sqlalchemy.orm import Session

from storage.errors import InvalidRecordError, NotFoundError
from storage.models import ConsoleServer, Sortie
from storage.models.base import utcnow
from storage.models.servers import SERVER_ID_LENGTH, SERVER_URL_LENGTH


def _changed(session: Session, statement: Executable) -> int:
    """Rows changed by a DML statement (its result is a CursorResult, the one with a rowcount)."""
    return cast(CursorResult[Any], session.execute(statement)).rowcount


@dataclass(frozen=True)
class SortieOwner:
    """The server that owns an open sortie, and whether its lease still holds."""

    server_id: str
    url: str
    alive: bool


def register_server(
    session: Session, server_id: str, *, url: str, lease_s: float, now: datetime | None = None
) -> ConsoleServer:
    """Record server ``server_id`` (reachable at ``url``) as alive for ``lease_s`` seconds."""
    if not server_id or len(server_id) > SERVER_ID_LENGTH:
        raise InvalidRecordError(f"a server id is 1-{SERVER_ID_LENGTH} characters: {server_id!r}")
    if not url or len(url) > SERVER_URL_LENGTH:
        raise InvalidRecordError(f"a server URL is 1-{SERVER_URL_LENGTH} characters")
    if lease_s <= 0:
        raise InvalidRecordError(f"a lease must be positive, got {lease_s}")
    now = now or utcnow()
    if session.get(ConsoleServer, server_id) is not None:
        raise InvalidRecordError(f"server {server_id!r} is already registered")
    server = ConsoleServer(
        id=server_id,
        url=url,
        started_at=now,
        heartbeat_at=now,
        lease_expires_at=now + timedelta(seconds=lease_s),
    )
    session.add(server)
    session.commit()
    return server


def renew_server(
    session: Session, server_id: str, *, lease_s: float, now: datetime | None = None
) -> bool:
    """Extend the lease by ``lease_s`` from now; False once it had already run out (or the
    server was stopped): then the server no longer owns its sorties."""
    now = now or utcnow()
    changed = _changed(
        session,
        update(ConsoleServer)
        .where(
            ConsoleServer.id == server_id,
            ConsoleServer.stopped_at.is_(None),
            ConsoleServer.lease_expires_at >= now,
        )
        .values(heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False),
    )
    session.commit()
    return changed > 0


def rejoin_server(
    session: Session, server_id: str, *, lease_s: float, now: datetime | None = None
) -> None:
    """A server that lost its lease takes a new one (after stopping what it flew), so the
    sorties it creates from now on are owned under a lease that holds."""
    now = now or utcnow()
    session.execute(
        update(ConsoleServer)
        .where(ConsoleServer.id == server_id)
        .values(
            heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_s), stopped_at=None
        )
        .execution_options(synchronize_session=False)
    )
    session.commit()


def release_server(session: Session, server_id: str, *, now: datetime | None = None) -> None:
    """A server stopping cleanly: its lease ends now (its sorties were ended by it)."""
    now = now or utcnow()
    session.execute(
        update(ConsoleServer)
        .where(ConsoleServer.id == server_id)
        .values(stopped_at=now, lease_expires_at=now)
        .execution_options(synchronize_session=False)
    )
    session.commit()


def claim_sortie(session: Session, sortie_id: int, server_id: str) -> None:
    """Make ``server_id`` the owner of open sortie ``sortie_id``."""
    changed = _changed(
        session,
        update(Sortie)
        .where(Sortie.id == sortie_id, Sortie.ended_at.is_(None))
        .values(owner_server_id=server_id)
        .execution_options(synchronize_session=False),
    )
    session.commit()
    if not changed:
        raise NotFoundError(f"sortie {sortie_id} is not open; it cannot be claimed")


def sortie_owner(
    session: Session, sortie_id: int, *, now: datetime | None = None
) -> SortieOwner | None:
    """The owner of sortie ``sortie_id`` if it is open and has one, else None."""
    now = now or utcnow()
    row = session.execute(
        select(ConsoleServer.id, ConsoleServer.url, ConsoleServer.lease_expires_at)
        .join(Sortie, Sortie.owner_server_id == ConsoleServer.id)
        .where(Sortie.id == sortie_id, Sortie.ended_at.is_(None))
    ).first()
    if row is None:
        return None
    return SortieOwner(server_id=row.id, url=row.url, alive=row.lease_expires_at >= now)


def recording_server(
    session: Session, sortie_id: int, *, now: datetime | None = None
) -> SortieOwner | None:
    """The server that flew sortie ``sortie_id`` (open or ended: its frames are on that
    server's disk), if it is known; ``alive`` says whether its lease still holds."""
    now = now or utcnow()
    row = session.execute(
        select(ConsoleServer.id, ConsoleServer.url, ConsoleServer.lease_expires_at)
        .join(Sortie, Sortie.owner_server_id == ConsoleServer.id)
        .where(Sortie.id == sortie_id)
    ).first()
    if row is None:
        return None
    return SortieOwner(server_id=row.id, url=row.url, alive=row.lease_expires_at >= now)


def live_servers(session: Session, *, now: datetime | None = None) -> list[ConsoleServer]:
    """The servers whose lease holds, oldest first."""
    now = now or utcnow()
    stmt = (
        select(ConsoleServer)
        .where(ConsoleServer.stopped_at.is_(None), ConsoleServer.lease_expires_at >= now)
        .order_by(ConsoleServer.started_at)
    )
    return list(session.scalars(stmt))


def reap_orphaned_sorties(
    session: Session, *, by_server: str, grace_s: float, now: datetime | None = None
) -> list[int]:
    """End every open sortie whose owner's lease ran out, or that has no owner and started
    more than ``grace_s`` ago; returns their ids. ``by_server`` is named in the notes."""
    now = now or utcnow()
    lapsed_owner = exists().where(
        ConsoleServer.id == Sortie.owner_server_id, ConsoleServer.lease_expires_at < now
    )
    orphan = or_(
        and_(Sortie.owner_server_id.is_not(None), lapsed_owner),
        and_(
            Sortie.owner_server_id.is_(None), Sortie.started_at < now - timedelta(seconds=grace_s)
        ),
    )
    candidates = list(
        session.execute(
            select(Sortie.id, Sortie.owner_server_id).where(Sortie.ended_at.is_(None), orphan)
        )
    )
    ended: list[int] = []
    for sortie_id, owner in candidates:
        why = (
            f"ended by server {by_server}: its owner, server {owner}, stopped renewing its lease"
            if owner is not None
            else f"ended by server {by_server}: left open by a server that stopped without"
            " ending it"
        )
        # Conditional on the same facts, so a renewal or a second reaper in between wins.
        changed = _changed(
            session,
            update(Sortie)
            .where(Sortie.id == sortie_id, Sortie.ended_at.is_(None), orphan)
            .values(ended_at=now, notes=why)
            .execution_options(synchronize_session=False),
        )
        if changed:
            ended.append(int(sortie_id))
    session.commit()
    return ended
