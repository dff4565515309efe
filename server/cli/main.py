"""Entry point of the ``spar`` command: one Typer app, a sub-command module per concern."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="spar",
    help="SPAR console: human-in-the-loop preference alignment for river-following drones.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command()
def version() -> None:
    """Print the installed SPAR version."""
    from importlib.metadata import version as pkg_version

    typer.echo(pkg_version("spar-console"))


def _register_commands() -> None:
    # Imported here rather than at module top so that `spar --help` stays fast and a
    # broken optional dependency of one command cannot take the others down.
    from server.cli.bench_command import bench_app

    app.add_typer(bench_app)
    from server.cli.sim_command import sim_command

    app.command("sim")(sim_command)
    from server.cli.db_command import db_app

    app.add_typer(db_app, name="db")
    from server.cli.pretrain_command import pretrain_command

    app.command("pretrain")(pretrain_command)
    from server.cli.serve_command import serve_command

    app.command("serve")(serve_command)
    from server.cli.users_command import users_app

    app.add_typer(users_app, name="users")
    from server.cli.sites_command import sites_app

    app.add_typer(sites_app, name="sites")
    from server.cli.vehicle_sim_command import vehicle_sim_command

    app.command("vehicle-sim")(vehicle_sim_command)
    from server.cli.worker_command import worker_command

    app.command("worker")(worker_command)


def run() -> None:
    """Console-script entry point."""
    _register_commands()
    app()


if __name__ == "__main__":
    run()
