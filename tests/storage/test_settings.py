from __future__ import annotations

from pathlib import Path

import pytest

from storage.errors import DatabaseNotMigratedError, DatabaseUnreachableError
from storage.migrate import open_migrated_engine
from storage.settings import StoreSettings


def test_defaults_env_and_explicit_values():
    default = StoreSettings.from_env({})
    assert default.data_dir == Path("data")
    assert default.database_url == f"sqlite:///{Path('data/spar.db').resolve()}"
    assert default.frames_dir == Path("data/frames")
    env = {"SPAR_DATA_DIR": "/srv/spar", "SPAR_DATABASE_URL": "postgresql://db/spar"}
    from_env = StoreSettings.from_env(env)
    assert from_env.data_dir == Path("/srv/spar")
    assert from_env.database_url == "postgresql://db/spar"
    explicit = StoreSettings.from_env(env, database_url="sqlite:///x.db", data_dir="/d")
    assert (explicit.database_url, explicit.data_dir) == ("sqlite:///x.db", Path("/d"))
    assert StoreSettings.from_env({"SPAR_DATA_DIR": "/srv/spar"}).database_url == (
        "sqlite:////srv/spar/spar.db"
    )


def test_open_migrated_engine_refuses_an_unmigrated_database(empty_db_url, db_url):
    with pytest.raises(DatabaseNotMigratedError, match="spar db upgrade"):
        open_migrated_engine(empty_db_url)
    open_migrated_engine(db_url).dispose()
    with pytest.raises(DatabaseUnreachableError, match="not a database URL"):
        open_migrated_engine("::nonsense::")


def test_sqlite_durability_level_comes_from_the_environment():
    assert StoreSettings.from_env({}).sqlite_synchronous == "FULL"
    relaxed = StoreSettings.from_env({"SPAR_SQLITE_SYNCHRONOUS": "normal"})
    assert relaxed.sqlite_synchronous == "NORMAL"
    with pytest.raises(ValueError, match="FULL or NORMAL"):
        StoreSettings.from_env({"SPAR_SQLITE_SYNCHRONOUS": "OFF"})
