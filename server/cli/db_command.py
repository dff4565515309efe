"""``spar db``: create or upgrade the preference store, show its revision, export sorties."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from sqlalchemy import Engine

from server.api.params import SQL_INT_MAX
from storage.db import make_engine, make_sessionmaker, parse_url
from storage.errors import DatabaseNotMigratedError, DatabaseUnreachableError, StorageError
from storage.settings import StoreSettings

db_app = typer.Typer(
    name="db",
    help="The preference store: migrations, status, export and import.",
    no_args_is_help=True,
)

UrlOption = Annotated[
    str | None,
    typer.Option("--url", help="Database URL (default: $SPAR_DATABASE_URL or SQLite in data dir)."),
]
DataDirOption = Annotated[
    Path | None,
    typer.Option("--data-dir", help="Data directory (default: $SPAR_DATA_DIR or ./data)."),
]

EXIT_NOT_MIGRATED = 1
EXIT_UNREACHABLE = 2


def _settings(url: str | None, data_dir: Path | None) -> StoreSettings:
    return StoreSettings.from_env(data_dir=data_dir, database_url=url)


def _fail(message: str, code: int) -> typer.Exit:
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    return typer.Exit(code)


@contextmanager
def _engine(settings: StoreSettings, *, create: bool = False) -> Iterator[Engine]:
    """An engine for the command, with store errors turned into a message and exit code.

    Only ``upgrade`` creates a missing SQLite file; the other commands say it is missing.
    """
    engine: Engine | None = None
    try:
        parsed = parse_url(settings.database_url)
        if not create and _missing_sqlite_file(parsed.get_backend_name(), parsed.database):
            raise DatabaseNotMigratedError(
                f"no database at {parsed.database}: run `spar db upgrade`"
            )
        engine = make_engine(parsed, sqlite_synchronous=settings.sqlite_synchronous)
        yield engine
    except DatabaseUnreachableError as exc:
        raise _fail(str(exc), EXIT_UNREACHABLE) from None
    except DatabaseNotMigratedError as exc:
        raise _fail(str(exc), EXIT_NOT_MIGRATED) from None
    except StorageError as exc:
        raise _fail(str(exc), EXIT_UNREACHABLE) from None
    finally:
        if engine is not None:
            engine.dispose()


def _missing_sqlite_file(backend: str, database: str | None) -> bool:
    if backend != "sqlite" or not database or database == ":memory:":
        return False
    return not Path(database).exists()


def _where(engine: Engine) -> str:
    return engine.url.render_as_string(hide_password=True)


@db_app.command()
def upgrade(url: UrlOption = None, data_dir: DataDirOption = None) -> None:
    """Create the database if needed and migrate it to the latest revision."""
    from storage.migrate import current_revision
    from storage.migrate import upgrade as run_upgrade

    settings = _settings(url, data_dir)
    with _engine(settings, create=True) as engine:
        before = current_revision(engine)
        after = run_upgrade(engine, data_dir=settings.data_dir)
        if before == after:
            typer.echo(f"{_where(engine)}: already at revision {after}")
        else:
            typer.echo(f"{_where(engine)}: upgraded from {before or 'empty'} to {after}")


@db_app.command()
def current(url: UrlOption = None, data_dir: DataDirOption = None) -> None:
    """Show the database's schema revision and whether it is up to date."""
    from storage.migrate import current_revision, head_revision

    with _engine(_settings(url, data_dir)) as engine:
        rev, head = current_revision(engine), head_revision()
        state = "up to date" if rev == head else "needs `spar db upgrade`"
        typer.echo(f"{_where(engine)}: revision {rev or 'empty'} (head {head}): {state}")


@db_app.command()
def check(url: UrlOption = None, data_dir: DataDirOption = None) -> None:
    """Exit 0 if the database is migrated, 1 (with what to run) if not, 2 if unreachable."""
    from storage.migrate import ensure_migrated

    with _engine(_settings(url, data_dir)) as engine:
        ensure_migrated(engine)
        typer.echo(f"{_where(engine)}: migrated")


def _parse_ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise _fail(f"sortie ids are comma-separated integers, got {text!r}", 2) from None
    if not ids:
        raise _fail("give at least one sortie id", 2)
    out_of_range = [i for i in ids if not 1 <= i <= SQL_INT_MAX]
    if out_of_range:  # the store's ids are 64-bit: the driver would overflow on these
        raise _fail(f"sortie ids are between 1 and {SQL_INT_MAX}, got {out_of_range[0]}", 2)
    return ids


@db_app.command("export")
def export_cmd(
    sorties: Annotated[str, typer.Option("--sorties", help="Comma-separated sortie ids.")],
    out: Annotated[Path, typer.Option("--out", help="Empty or new directory to write.")],
    fmt: Annotated[str, typer.Option("--format", help="parquet or minari.")] = "parquet",
    url: UrlOption = None,
    data_dir: DataDirOption = None,
) -> None:
    """Export sorties to Parquet (a row per step, frames beside) or a Minari dataset."""
    from storage.export_minari import export_minari
    from storage.export_parquet import export_parquet
    from storage.frames import FrameStore
    from storage.migrate import ensure_migrated

    exporters: dict[str, Callable[..., object]] = {
        "parquet": export_parquet,
        "minari": export_minari,
    }
    if fmt not in exporters:
        raise _fail(f"--format must be parquet or minari, got {fmt!r}", 2)
    ids = _parse_ids(sorties)
    settings = _settings(url, data_dir)
    with _engine(settings) as engine:
        ensure_migrated(engine)
        with make_sessionmaker(engine)() as session:
            if fmt == "parquet":
                export_parquet(session, ids, out, frames=FrameStore(settings.frames_dir))
            else:
                export_minari(session, ids, out)
    typer.echo(f"exported {len(ids)} sorties to {out} ({fmt})")


@db_app.command("import")
def import_cmd(
    src: Annotated[Path, typer.Argument(help="A directory written by `spar db export`.")],
    url: UrlOption = None,
    data_dir: DataDirOption = None,
) -> None:
    """Import a Parquet export (sorties, steps, relabels and frames) in one transaction."""
    from storage.export_parquet import import_parquet
    from storage.frames import FrameStore
    from storage.migrate import ensure_migrated

    settings = _settings(url, data_dir)
    with _engine(settings) as engine:
        ensure_migrated(engine)
        with make_sessionmaker(engine)() as session:
            ids = import_parquet(session, src, frames=FrameStore(settings.frames_dir))
    typer.echo(f"imported sorties as {', '.join(map(str, ids))}")
