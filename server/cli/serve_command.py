"""``spar serve``: the console (FastAPI + the viser map) on the embedded defaults."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from server.settings import ServerSettings


def serve_command(
    host: Annotated[str | None, typer.Option(help="Address to bind (default 127.0.0.1).")] = None,
    port: Annotated[int | None, typer.Option(help="Console port (default 8000).")] = None,
    map_port: Annotated[
        int | None,
        typer.Option(help="viser's internal loopback port (default 8080; browsers use /map/)."),
    ] = None,
    data_dir: Annotated[
        Path | None, typer.Option(help="Data directory (default $SPAR_DATA_DIR or ./data).")
    ] = None,
    no_map: Annotated[bool, typer.Option("--no-map", help="Run without the 3-D map.")] = False,
    log_level: Annotated[str, typer.Option(help="debug, info, warning, error.")] = "info",
    vehicle: Annotated[
        str | None,
        typer.Option(help="sim (default), mavlink (a real autopilot) or mavlink-sim."),
    ] = None,
    url: Annotated[
        str | None, typer.Option(help="mavlink: the autopilot, e.g. udpin://0.0.0.0:14540.")
    ] = None,
    video: Annotated[
        str | None, typer.Option(help="mavlink: the camera stream (rtsp://...) or device index.")
    ] = None,
    site: Annotated[
        str | None, typer.Option(help="mavlink: an imported site (its corridor is the fence).")
    ] = None,
    min_satellites: Annotated[
        int | None,
        typer.Option(help="mavlink: no take-off with fewer GPS satellites (default 9)."),
    ] = None,
) -> None:
    """Serve the console until Ctrl-C; open sorties are ended cleanly on the way out."""
    import uvicorn
    from pydantic import ValidationError

    overrides: dict[str, object] = {}
    if host is not None:
        overrides["host"] = host
    if port is not None:
        overrides["port"] = port
    if map_port is not None:
        overrides["map_port"] = map_port
    if data_dir is not None:
        overrides["data_dir"] = data_dir
    if no_map:
        overrides["map_enabled"] = False
    for key, value in (
        ("vehicle", vehicle),
        ("vehicle_url", url),
        ("video", video),
        ("site", site),
        ("min_satellites", min_satellites),
    ):
        if value is not None:
            overrides[key] = value
    try:
        settings = ServerSettings.model_validate(overrides)
    except ValidationError as exc:
        typer.echo(f"error: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}", err=True)
        raise typer.Exit(2) from exc
    if settings.port == settings.map_port:
        typer.echo("error: --port and --map-port must differ", err=True)
        raise typer.Exit(2)
    if settings.map_enabled:  # viser's port is internal: the map is served at /map/
        from server.map.proxy import require_loopback
        from server.map.scene import MapError

        try:
            require_loopback(settings.map_host)
        except MapError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc
    busy = [
        f"{what} port {p} on {h}"
        for what, h, p, wanted in (
            ("console", settings.host, settings.port, True),
            ("map", settings.map_host, settings.map_port, settings.map_enabled),
        )
        if wanted and not _port_free(h, p)
    ]
    if busy:
        typer.echo(
            f"error: {' and '.join(busy)} already in use: stop what holds it or choose"
            " another with --port / --map-port",
            err=True,
        )
        raise typer.Exit(2)
    try:  # a wrong vehicle setup is said now, not when the first sortie starts
        from core.perception.water_segmenter import WaterSegmenterParams
        from server.sorties.vehicles import mavlink_settings

        mavlink_settings(settings)
        WaterSegmenterParams.from_dict(dict(settings.segmenter_params))
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    level = log_level.upper()
    if level not in ("DEBUG", "INFO", "WARNING", "ERROR"):
        typer.echo(f"error: unknown log level {log_level!r}", err=True)
        raise typer.Exit(2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from server.app import create_app

    app = create_app(settings)
    typer.echo(f"SPAR console: {settings.console_url}   (Ctrl-C to stop)", err=True)
    try:
        # proxy_headers off: uvicorn would believe X-Forwarded-For from any loopback peer;
        # the app believes it only from SPAR_TRUSTED_PROXIES (server.app).
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            log_level=log_level.lower(),
            proxy_headers=False,
        )
    except OSError as exc:
        typer.echo(f"error: cannot serve on {settings.host}:{settings.port}: {exc}", err=True)
        raise typer.Exit(2) from exc


def _port_free(host: str, port: int) -> bool:
    """Whether ``host:port`` can be bound now (the server binds it a moment later)."""
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True
