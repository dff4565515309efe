"""``spar vehicle-sim``: the MAVLink vehicle simulator in the foreground (faults on stdin)."""

from __future__ import annotations

from typing import Annotated

import typer


def vehicle_sim_command(
    url: Annotated[
        str, typer.Option("--url", help="pymavlink endpoint the simulator sends to.")
    ] = "udpout:127.0.0.1:14540",
    preset: Annotated[str, typer.Option("--preset", help="easy, medium or hard.")] = "medium",
    river_seed: Annotated[int, typer.Option("--river-seed", min=0)] = 0,
    ic_seed: Annotated[int, typer.Option("--ic-seed", min=0)] = 0,
    speed: Annotated[float, typer.Option("--speed", min=0.1, max=100.0, help="m/s")] = 12.0,
    video_port: Annotated[
        int, typer.Option("--video-port", min=0, max=65535, help="FPV as MJPEG here (0: off).")
    ] = 0,
    video_host: Annotated[str, typer.Option("--video-host", help="FPV stream address.")] = (
        "127.0.0.1"
    ),
    no_stdin: Annotated[
        bool, typer.Option("--no-stdin", help="No faults on stdin: run until SIGTERM / Ctrl-C.")
    ] = False,
    log: Annotated[
        str | None,
        typer.Option("--log", help="Append each command and setpoint received (JSON lines)."),
    ] = None,
) -> None:
    """A PX4-speaking autopilot flying the simulator's river; connect with udpin://."""
    from core.sim.errors import SimConfigError
    from core.vehicle.sim_cli import main

    argv = ["--url", url, "--preset", preset, "--river-seed", str(river_seed)]
    argv += ["--ic-seed", str(ic_seed), "--speed", str(speed)]
    argv += ["--video-port", str(video_port), "--video-host", video_host]
    argv += ["--no-stdin"] if no_stdin else []
    argv += ["--log", log] if log else []
    try:
        raise typer.Exit(main(argv))
    except SimConfigError as exc:
        typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
        raise typer.Exit(2) from None
