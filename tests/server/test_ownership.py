"""This server's lease: the heartbeat renews it, reaps other servers' orphans, and stops
this server's sorties once it has lost it."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import update

from server.ownership import ServerLease, new_server_id
from storage.db import make_sessionmaker
from storage.models import ConsoleServer, Sortie
from storage.models.base import utcnow
from storage.recorder import SortieRecorder
from storage.server_leases import register_server
from tests.storage import conftest as store_fixtures

sqlite_template = store_fixtures.sqlite_template
pg_cluster = store_fixtures.pg_cluster
pg_template = store_fixtures.pg_template
backend = store_fixtures.backend
db_url = store_fixtures.db_url
engine = store_fixtures.engine
session = store_fixtures.session
world = store_fixtures.world


def test_a_beat_renews_and_ends_the_sorties_of_a_server_whose_lease_ran_out(engine, session, world):
    sessions = make_sessionmaker(engine)
    past = utcnow() - timedelta(seconds=60)
    register_server(session, "dead", url="http://dead", lease_s=5, now=past)
    orphan = SortieRecorder(engine).start_sortie(
        vehicle_id=world.vehicle_id, owner_server_id="dead"
    )
    reaped: list[list[int]] = []
    lease = ServerLease(sessions, "me", url="http://me", lease_s=5, on_reaped=reaped.append)
    lease.start()
    try:
        lease.beat()
    finally:
        lease.stop()
    assert reaped == [[orphan]] and lease.losses == 0
    session.expire_all()
    row = session.get(Sortie, orphan)
    assert row is not None and row.ended_at is not None and "server dead" in (row.notes or "")
    me = session.get(ConsoleServer, "me")
    assert me is not None and me.stopped_at is not None  # released at stop


def test_a_server_that_lost_its_lease_stops_its_sorties_once_and_takes_a_new_one(engine, session):
    sessions = make_sessionmaker(engine)
    stops: list[str] = []
    lease = ServerLease(
        sessions, "late", url="http://late", lease_s=5, on_lost=lambda: stops.append("x")
    )
    lease.start()
    try:
        # A stall longer than the lease: the store says it ran out before this beat.
        session.execute(
            update(ConsoleServer)
            .where(ConsoleServer.id == "late")
            .values(lease_expires_at=utcnow() - timedelta(seconds=1))
        )
        session.commit()
        lease.beat()
        lease.beat()
    finally:
        lease.stop()
    assert stops == ["x"] and lease.losses == 1
    session.expire_all()
    row = session.get(ConsoleServer, "late")
    assert row is not None and row.stopped_at is not None  # released at stop, after rejoining


def test_server_ids_are_unique_per_process_start():
    assert new_server_id() != new_server_id()
