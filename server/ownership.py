"""This server's lease in the store: who flies which sortie when several servers share one.

Every ``spar serve`` registers itself in ``console_servers`` with the URL the others
reach it at, and a heartbeat thread renews its lease every ``lease_s / 4`` seconds. The
same thread ends the sorties of servers whose lease ran out (``reap_orphaned_sorties``),
so a server that dies has its sorties ended, with a note saying so, within
``lease_s + lease_s / 4`` seconds by any other server (or by itself, restarted).

A server whose own renewal fails because the lease had already run out (a stall, a
database outage longer than the lease) no longer owns its sorties: another server may
have ended them. It stops them itself (``on_lost``); the store refuses their steps in any
case, so none can fly on unrecorded. Then it takes a new lease, so that the sorties
it creates from then on are owned again. Between the owner's death and the reaping, a
vehicle is held by its own link: the built-in simulator stops with its process; a MAVLink
vehicle leaves offboard mode and holds once setpoints stop for 0.5 s
(``core.vehicle.simulator.OFFBOARD_SETPOINT_TIMEOUT_S``; PX4's ``COM_OF_LOSS_T`` on a real
autopilot).
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
from collections.abc import Callable

from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from storage.server_leases import (
    reap_orphaned_sorties,
    register_server,
    rejoin_server,
    release_server,
    renew_server,
)

log = logging.getLogger("spar.serve")

DEFAULT_LEASE_S = 10.0


def new_server_id() -> str:
    """host:pid:random — unique per process, readable in the notes of a reaped sortie."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"


class ServerLease:
    """Registers this server, renews its lease and reaps other servers' orphaned sorties."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        server_id: str,
        *,
        url: str,
        lease_s: float = DEFAULT_LEASE_S,
        on_lost: Callable[[], None] | None = None,
        on_reaped: Callable[[list[int]], None] | None = None,
    ) -> None:
        self.sessions, self.server_id, self.url, self.lease_s = sessions, server_id, url, lease_s
        self.interval_s = lease_s / 4
        self.on_lost, self.on_reaped = on_lost, on_reaped
        self.losses = 0  # how often the lease ran out before a renewal (a stall, an outage)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="server-lease", daemon=True)

    def start(self) -> None:
        """Register (a clear error if the store refuses) and start the heartbeat."""
        with self.sessions() as session:
            register_server(session, self.server_id, url=self.url, lease_s=self.lease_s)
        self._thread.start()

    def stop(self) -> None:
        """Stop the heartbeat and end the lease now (call after this server's sorties ended)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        try:
            with self.sessions() as session:
                release_server(session, self.server_id)
        except SQLAlchemyError as exc:  # the lease then simply runs out
            log.warning("could not release the lease of server %s: %s", self.server_id, exc)

    def beat(self) -> None:
        """One heartbeat: renew, then reap. Run by the thread; callable from tests."""
        with self.sessions() as session:
            if not renew_server(session, self.server_id, lease_s=self.lease_s):
                self.losses += 1
                log.error("server %s lost its lease; stopping its sorties", self.server_id)
                if self.on_lost is not None:
                    self.on_lost()
                rejoin_server(session, self.server_id, lease_s=self.lease_s)
                return
            reaped = reap_orphaned_sorties(session, by_server=self.server_id, grace_s=self.lease_s)
        if reaped:
            log.warning("ended sortie(s) %s: their server stopped renewing its lease", reaped)
            if self.on_reaped is not None:
                self.on_reaped(reaped)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.beat()
            except SQLAlchemyError as exc:  # a database blip: the next beat retries
                log.warning("heartbeat of server %s failed: %s", self.server_id, exc)
