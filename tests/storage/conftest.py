"""Storage fixtures: every test that takes ``db_url`` runs on SQLite and on PostgreSQL.

PostgreSQL comes from a throwaway cluster started once per session from the installed
server binaries; each test gets its own database copied from a migrated template, so
tests stay independent and fast. Missing binaries fail the PostgreSQL tests loudly.
"""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from storage.db import make_engine, make_sessionmaker
from storage.fleet import get_or_create_sim_scenario, get_or_create_vehicle
from storage.migrate import upgrade
from storage.models import Role, User
from storage.testing.pg_cluster import PostgresCluster
from storage.users import create_user

BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[PostgresCluster]:
    with PostgresCluster() as cluster:
        yield cluster


@pytest.fixture(scope="session")
def pg_template(pg_cluster: PostgresCluster) -> str:
    name = "spar_template"
    engine = make_engine(pg_cluster.create_database(name))
    upgrade(engine)
    engine.dispose()  # a template must have no open connections
    return name


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sqlite-template") / "spar.db"
    engine = make_engine(f"sqlite:///{path}")
    upgrade(engine)
    engine.dispose()  # closing the last connection folds the WAL back into the file
    return path


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def db_url(backend: str, request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A freshly migrated, empty database of the current backend."""
    if backend == "sqlite":
        template: Path = request.getfixturevalue("sqlite_template")
        target = tmp_path / "db" / "spar.db"
        target.parent.mkdir()
        shutil.copyfile(template, target)
        yield f"sqlite:///{target}"
        return
    cluster: PostgresCluster = request.getfixturevalue("pg_cluster")
    name = f"t_{uuid.uuid4().hex[:12]}"
    url = cluster.create_database(name, template=request.getfixturevalue("pg_template"))
    yield url
    cluster.drop_database(name)


@pytest.fixture
def empty_db_url(backend: str, request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A database of the current backend that was never migrated."""
    if backend == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty' / 'spar.db'}"
        return
    cluster: PostgresCluster = request.getfixturevalue("pg_cluster")
    name = f"e_{uuid.uuid4().hex[:12]}"
    yield cluster.create_database(name)
    cluster.drop_database(name)


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    eng = make_engine(db_url)
    yield eng
    eng.dispose()


@pytest.fixture
def session(engine: Engine) -> Iterator[Session]:
    with make_sessionmaker(engine)() as s:
        yield s


@dataclass(frozen=True)
class World:
    """The rows almost every test needs: people, a vehicle and a simulated scenario."""

    admin: User
    annotator: User
    overseer: User
    vehicle_id: int
    scenario_id: int


@pytest.fixture
def world(session: Session) -> World:
    # No passwords: argon2id is deliberately slow and only the auth tests need it.
    admin = create_user(session, username="ada", role=Role.ADMIN, password=None)
    annotator = create_user(session, username="ann", role=Role.ANNOTATOR, password=None)
    overseer = create_user(session, username="otto", role=Role.OVERSEER, password=None)
    vehicle = get_or_create_vehicle(session, name="sim-1")
    scenario = get_or_create_sim_scenario(session, preset="medium", river_seed=0)
    return World(admin, annotator, overseer, vehicle.id, scenario.id)
