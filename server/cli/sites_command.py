"""``spar sites``: import a real site (GeoJSON river + launch point), list the imported ones.

The scenario row (name, launch-point origin) goes to the store through
``storage.fleet.get_or_create_site_scenario``; the projected geometry (ENU corridor,
centre line, width) is a JSON file under ``<data dir>/sites/``, named in the scenario's
description. A file is validated completely before anything is written, and a re-import
of the same name with another geometry is refused: nothing is stored then.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from core.vehicle.sites import SiteFormatError, SiteGeometry, load_site_file
from server.cli.db_command import DataDirOption, UrlOption, _engine, _fail, _settings
from server.sites import SITES_DIR, geometry_path, load_site

__all__ = ["geometry_path", "import_site", "list_sites", "load_site", "sites_app"]

sites_app = typer.Typer(
    name="sites",
    help="Real sites: the river's water or centre line and a launch point, from GeoJSON.",
    no_args_is_help=True,
)

EXIT_BAD_FILE = 2


@sites_app.command("import")
def import_site(
    file: Annotated[Path, typer.Argument(help="GeoJSON FeatureCollection of the site.")],
    name: Annotated[
        str | None, typer.Option("--name", help="Site name (default: the file's).")
    ] = None,
    url: UrlOption = None,
    data_dir: DataDirOption = None,
) -> None:
    """Validate a site file, project it to ENU at its launch point and store it."""
    from storage.errors import InvalidRecordError
    from storage.fleet import get_or_create_site_scenario
    from storage.migrate import ensure_migrated

    try:
        site = load_site_file(file, name=name)
    except SiteFormatError as exc:
        raise _fail(f"{file}: {exc}", EXIT_BAD_FILE) from None
    settings = _settings(url, data_dir)
    target = geometry_path(settings.data_dir, site.name)
    payload = json.dumps(site.to_json(), indent=1) + "\n"
    if target.exists() and target.read_text() != payload:
        raise _fail(
            f"a site named {site.name!r} exists with another geometry; choose another --name",
            EXIT_BAD_FILE,
        )
    with _engine(settings) as engine:
        ensure_migrated(engine)
        from storage.db import make_sessionmaker

        tmp = target.with_suffix(".json.tmp")
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(payload)
        o = site.origin
        try:
            with make_sessionmaker(engine)() as session:
                scenario = get_or_create_site_scenario(
                    session,
                    site_name=site.name,
                    origin=(o.lat_deg, o.lon_deg, o.alt_m),
                    description=f"geometry: {SITES_DIR}/{target.name}",
                )
                scenario_id = scenario.id
                stored = (scenario.origin_lat_deg, scenario.origin_lon_deg)
        except InvalidRecordError as exc:
            tmp.unlink(missing_ok=True)
            raise _fail(str(exc), EXIT_BAD_FILE) from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if stored != (o.lat_deg, o.lon_deg):
            # An older scenario of that name (imported elsewhere): leave both as they are.
            tmp.unlink(missing_ok=True)
            raise _fail(
                f"scenario site:{site.name} exists with another origin; choose another --name",
                EXIT_BAD_FILE,
            )
        os.replace(tmp, target)
    area = _outline_area_m2(site)
    typer.echo(
        f"site {site.name!r} ({site.kind}) stored as scenario {scenario_id}: origin"
        f" {o.lat_deg:.6f}, {o.lon_deg:.6f}; corridor {len(site.corridor_m)} vertices,"
        f" {area / 1e4:.1f} ha; geometry in {target}"
    )


@sites_app.command("list")
def list_sites(data_dir: DataDirOption = None) -> None:
    """The imported sites' names, kinds and origins."""
    settings = _settings(None, data_dir)
    folder = settings.data_dir / SITES_DIR
    files = sorted(folder.glob("*.json")) if folder.is_dir() else []
    if not files:
        typer.echo("no sites imported (spar sites import FILE)")
    for f in files:
        site = SiteGeometry.from_json(json.loads(f.read_text()))
        typer.echo(f"{site.name}\t{site.kind}\t{site.origin.lat_deg:.6f},{site.origin.lon_deg:.6f}")


def _outline_area_m2(site: SiteGeometry) -> float:
    x, y = site.corridor_m[:, 0], site.corridor_m[:, 1]
    import numpy as np

    return abs(0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))
