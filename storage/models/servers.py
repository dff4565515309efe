"""Console server processes sharing one store, each under a lease it renews."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from storage.models.base import Base, UtcDateTime, utcnow

SERVER_ID_LENGTH = 96
SERVER_URL_LENGTH = 512


class ConsoleServer(Base):
    """One ``spar serve`` process: where the others reach it, and until when it is alive.

    A sortie's owner (``Sortie.owner_server_id``) is the server that flies it; the owner's
    lease, renewed by its heartbeat, is what tells every other server the sortie is live.
    """

    __tablename__ = "console_servers"

    id: Mapped[str] = mapped_column(String(SERVER_ID_LENGTH), primary_key=True)
    # The base URL the other servers use to reach this one (its internal address).
    url: Mapped[str] = mapped_column(String(SERVER_URL_LENGTH))
    started_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    lease_expires_at: Mapped[datetime] = mapped_column(UtcDateTime)
    stopped_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
