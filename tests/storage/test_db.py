"""The store's connection checks: a ping that passes the driver's error on, and the
start-up check that names where it could not connect."""

from __future__ import annotations

import pytest
from sqlalchemy.exc import OperationalError

from storage.db import check_connection, make_engine, ping
from storage.errors import DatabaseUnreachableError


def test_a_reachable_store_answers_both_checks(engine):
    ping(engine)
    check_connection(engine)


def test_an_unreachable_store_fails_the_ping_with_the_drivers_error(tmp_path):
    # A directory where the database file should be: SQLite cannot open it.
    engine = make_engine(f"sqlite:///{tmp_path}")
    with pytest.raises(OperationalError):
        ping(engine)
    with pytest.raises(DatabaseUnreachableError, match=r"^cannot connect to sqlite:///"):
        check_connection(engine)
    engine.dispose()
