"""``spar worker``: run queued retrain jobs from the store until Ctrl-C / SIGTERM."""

from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from server.cli.db_command import EXIT_NOT_MIGRATED, EXIT_UNREACHABLE

# The database is all a worker needs: checkpoints are read from it and its candidates
# written to it (storage.checkpoint_blobs), so a worker on any host shares no disk.
DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        "--url",
        help="Database URL (default: $SPAR_DATABASE_URL or SQLite in the data dir).",
    ),
]
DataDirOption = Annotated[
    Path | None,
    typer.Option(
        "--data-dir",
        help="Data directory (default: $SPAR_DATA_DIR or ./data): only the default SQLite"
        " file and checkpoint files from before migration 0008 are looked for there.",
    ),
]

NameOption = Annotated[
    str | None, typer.Option("--name", help="Worker name in the job records (default host:pid).")
]


def worker_command(
    url: DbOption = None,
    data_dir: DataDirOption = None,
    name: NameOption = None,
    lease: Annotated[
        float,
        typer.Option("--lease", min=1.0, help="Seconds a claimed job is held without a beat."),
    ] = 30.0,
    poll: Annotated[
        float, typer.Option("--poll", min=0.01, help="Seconds between looks at an empty queue.")
    ] = 0.05,  # server.worker.process.DEFAULT_POLL_S (not imported here: it loads torch)
    floor: Annotated[
        float | None,
        typer.Option(
            "--gate-floor",
            min=0.0,
            max=1.0,
            help="Gate: lowest candidate / reference mean reward and coverage (default 0.8).",
        ),
    ] = None,
    alpha: Annotated[
        float | None,
        typer.Option(
            "--gate-alpha", min=0.0, max=1.0, help="Gate: one-sided test level (default 0.05)."
        ),
    ] = None,
    gate_rivers: Annotated[
        int | None,
        typer.Option("--gate-rivers", min=1, help="Gate: held-out rivers flown (default 16)."),
    ] = None,
    gate_ics: Annotated[
        int | None,
        typer.Option("--gate-ics", min=1, help="Gate: initial conditions per river (default 12)."),
    ] = None,
    min_interventions: Annotated[
        int | None,
        typer.Option(
            "--min-interventions",
            min=0,
            help="Refuse a retrain on fewer usable interventions (default 10).",
        ),
    ] = None,
    once: Annotated[
        bool, typer.Option("--once", help="Run the queued jobs, then exit when the queue is empty.")
    ] = False,
) -> None:
    """Take queued retrain jobs one at a time: retrain, store the candidate, run the gate.

    Several workers (on several hosts) may share one PostgreSQL store: each needs only its
    URL, no shared data directory. Use one worker with SQLite.
    The first Ctrl-C / SIGTERM finishes the job in hand and exits.
    """
    from dataclasses import replace

    from core.learn.gate_settings import FULL_GATE, GateSettings
    from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS
    from server.worker import Worker, WorkerSettings
    from server.worker.process import default_worker_name, warm_up
    from storage.errors import DatabaseNotMigratedError, DatabaseUnreachableError
    from storage.migrate import open_migrated_engine
    from storage.settings import StoreSettings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    store = StoreSettings.from_env(data_dir=data_dir, database_url=url)
    try:
        gate: GateSettings = replace(
            FULL_GATE,
            relative_floor=FULL_GATE.relative_floor if floor is None else floor,
            alpha=FULL_GATE.alpha if alpha is None else alpha,
            n_rivers=gate_rivers or FULL_GATE.n_rivers,
            ics_per_river=gate_ics or FULL_GATE.ics_per_river,
        )
        settings = WorkerSettings(
            name=name or default_worker_name(),
            lease_s=lease,
            heartbeat_s=lease / 6,
            poll_s=poll,
            gate=gate,
            min_interventions=PRODUCT_DEFAULT_MIN_INTERVENTIONS
            if min_interventions is None
            else min_interventions,
        )
        engine = open_migrated_engine(
            store.database_url, sqlite_synchronous=store.sqlite_synchronous
        )
    except ValueError as exc:
        typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
        raise typer.Exit(2) from None
    except DatabaseNotMigratedError as exc:
        typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
        raise typer.Exit(EXIT_NOT_MIGRATED) from None
    except DatabaseUnreachableError as exc:
        typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
        raise typer.Exit(EXIT_UNREACHABLE) from None
    worker = Worker(engine, Path(store.data_dir), settings)

    def _stop(signum: int, _frame: FrameType | None) -> None:
        typer.echo(f"{signal.Signals(signum).name}: finishing the job in hand, then exiting")
        worker.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    warm_up()  # torch's one-time costs before the start line (and before the first job)
    where = engine.url.render_as_string(hide_password=True)
    typer.echo(f"worker {settings.name} on {where} (checkpoints in the database)")

    def _announce_ready() -> None:  # after the gate's warm-up flights, before the first claim
        if worker.ready.wait():
            typer.echo(f"worker {settings.name} ready: gate warmed up")

    threading.Thread(target=_announce_ready, name="worker-ready", daemon=True).start()
    try:
        n = worker.run(exit_when_idle=once)
    finally:
        engine.dispose()
    typer.echo(f"worker {settings.name}: {n} jobs run, stopped")
