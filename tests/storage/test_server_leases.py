"""Server leases and sortie ownership, on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import timedelta

import pytest

from storage.errors import InvalidRecordError, NotFoundError, SortieClosedError
from storage.models import Sortie
from storage.models.base import utcnow
from storage.recorder import SortieRecorder
from storage.server_leases import (
    claim_sortie,
    live_servers,
    reap_orphaned_sorties,
    register_server,
    release_server,
    renew_server,
    sortie_owner,
)

LEASE_S = 10.0


def test_an_owned_sortie_names_its_live_owner(engine, session, world):
    register_server(session, "a", url="http://10.0.0.1:8000", lease_s=LEASE_S)
    sortie_id = SortieRecorder(engine).start_sortie(vehicle_id=world.vehicle_id)
    claim_sortie(session, sortie_id, "a")
    owner = sortie_owner(session, sortie_id)
    assert owner is not None and (owner.server_id, owner.url, owner.alive) == (
        "a",
        "http://10.0.0.1:8000",
        True,
    )
    later = utcnow() + timedelta(seconds=LEASE_S + 1)
    assert sortie_owner(session, sortie_id, now=later).alive is False  # type: ignore[union-attr]
    assert [s.id for s in live_servers(session)] == ["a"]


def test_a_lease_renews_only_while_it_holds_and_a_release_ends_it(session):
    t0 = utcnow()
    register_server(session, "a", url="http://a", lease_s=LEASE_S, now=t0)
    assert renew_server(session, "a", lease_s=LEASE_S, now=t0 + timedelta(seconds=5))
    # Too late: others may have ended what it flew; it must not come back to life.
    assert not renew_server(session, "a", lease_s=LEASE_S, now=t0 + timedelta(seconds=16))
    register_server(session, "b", url="http://b", lease_s=LEASE_S, now=t0)
    release_server(session, "b", now=t0 + timedelta(seconds=1))
    assert not renew_server(session, "b", lease_s=LEASE_S, now=t0 + timedelta(seconds=2))
    assert [s.id for s in live_servers(session, now=t0 + timedelta(seconds=3))] == ["a"]
    assert live_servers(session, now=t0 + timedelta(seconds=16)) == []


def test_bad_registrations_are_refused_with_a_reason(session):
    with pytest.raises(InvalidRecordError, match="server id"):
        register_server(session, "", url="http://a", lease_s=LEASE_S)
    with pytest.raises(InvalidRecordError, match="lease must be positive"):
        register_server(session, "a", url="http://a", lease_s=0)
    register_server(session, "a", url="http://a", lease_s=LEASE_S)
    with pytest.raises(InvalidRecordError, match="already registered"):
        register_server(session, "a", url="http://a", lease_s=LEASE_S)


def test_reaping_ends_the_sorties_of_a_lapsed_owner_only_and_they_take_no_more_steps(
    engine, session, world
):
    t0 = utcnow()
    recorder = SortieRecorder(engine)
    register_server(session, "dead", url="http://dead", lease_s=LEASE_S, now=t0)
    register_server(session, "alive", url="http://alive", lease_s=LEASE_S, now=t0)
    lost = recorder.start_sortie(vehicle_id=world.vehicle_id)
    kept = recorder.start_sortie(vehicle_id=world.vehicle_id)
    claim_sortie(session, lost, "dead")
    claim_sortie(session, kept, "alive")
    later = t0 + timedelta(seconds=LEASE_S + 1)
    assert renew_server(session, "alive", lease_s=LEASE_S, now=later - timedelta(seconds=2))
    assert reap_orphaned_sorties(session, by_server="alive", grace_s=LEASE_S, now=later) == [lost]
    assert reap_orphaned_sorties(session, by_server="other", grace_s=LEASE_S, now=later) == []
    session.expire_all()
    row = session.get(Sortie, lost)
    assert row is not None and row.ended_at is not None
    assert row.notes == (
        "ended by server alive: its owner, server dead, stopped renewing its lease"
    )
    kept_row = session.get(Sortie, kept)
    assert kept_row is not None and kept_row.ended_at is None
    assert sortie_owner(session, lost) is None
    # The dead server, were it to come back, cannot record (and so cannot fly) the sortie.
    with pytest.raises(SortieClosedError):
        recorder.end_sortie(lost, end_reason=None)
    with pytest.raises(NotFoundError):
        claim_sortie(session, lost, "dead")


def test_an_ownerless_sortie_is_an_orphan_only_after_the_grace(engine, session, world):
    sortie_id = SortieRecorder(engine).start_sortie(vehicle_id=world.vehicle_id)
    now = utcnow()
    assert reap_orphaned_sorties(session, by_server="s", grace_s=30, now=now) == []
    soon = now + timedelta(seconds=31)
    assert reap_orphaned_sorties(session, by_server="s", grace_s=30, now=soon) == [sortie_id]
    session.expire_all()
    row = session.get(Sortie, sortie_id)
    assert row is not None and "left open by a server" in (row.notes or "")
