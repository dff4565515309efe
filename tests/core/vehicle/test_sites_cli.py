"""``spar sites import``: stored as a scenario with its geometry beside the data, or refused."""

from __future__ import annotations

import json

from sqlalchemy import select
from typer.testing import CliRunner

from server.cli.db_command import db_app
from server.cli.sites_command import geometry_path, load_site, sites_app
from storage.db import make_engine, make_sessionmaker
from storage.models import Scenario
from tests.core.vehicle.test_sites import centreline_site, polygon_site

runner = CliRunner()


def setup(tmp_path):
    data_dir = tmp_path / "data"
    url = f"sqlite:///{tmp_path / 'spar.db'}"
    assert runner.invoke(db_app, ["upgrade", "--url", url]).exit_code == 0
    return data_dir, url


def scenarios(url):
    engine = make_engine(url)
    try:
        with make_sessionmaker(engine)() as s:
            return [
                (sc.name, sc.kind, sc.origin_lat_deg, sc.description)
                for sc in s.scalars(select(Scenario))
            ]
    finally:
        engine.dispose()


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_import_stores_the_scenario_and_the_projected_geometry(tmp_path):
    data_dir, url = setup(tmp_path)
    path = write(tmp_path, "site.geojson", centreline_site())
    args = ["import", str(path), "--url", url, "--data-dir", str(data_dir)]
    result = runner.invoke(sites_app, args)
    assert result.exit_code == 0, result.output
    assert "site 'Limmat reach' (centreline) stored as scenario" in result.output
    [(name, kind, lat, description)] = scenarios(url)
    assert name == "site:Limmat reach" and kind == "site" and abs(lat - 47.3977) < 1e-9
    assert description == "geometry: sites/Limmat_reach.json"
    site = load_site(data_dir, "Limmat reach")
    assert site.width_m == 20.0 and geometry_path(data_dir, "Limmat reach").is_file()
    # The same file again changes nothing.
    assert runner.invoke(sites_app, args).exit_code == 0
    assert len(scenarios(url)) == 1
    listed = runner.invoke(sites_app, ["list", "--data-dir", str(data_dir)])
    assert "Limmat reach\tcentreline" in listed.output


def test_a_bad_file_stores_nothing(tmp_path):
    data_dir, url = setup(tmp_path)
    bad = centreline_site()
    bad["features"][1]["geometry"]["coordinates"][0] = [8.5, 123.0]
    path = write(tmp_path, "bad.geojson", bad)
    result = runner.invoke(
        sites_app, ["import", str(path), "--url", url, "--data-dir", str(data_dir)]
    )
    assert (
        result.exit_code == 2
        and "latitude 123" in result.output
        and "Traceback" not in result.output
    )
    assert scenarios(url) == [] and not (data_dir / "sites").exists()


def test_another_geometry_under_an_existing_name_is_refused(tmp_path):
    data_dir, url = setup(tmp_path)
    first = write(tmp_path, "a.geojson", centreline_site())
    assert (
        runner.invoke(
            sites_app, ["import", str(first), "--url", url, "--data-dir", str(data_dir)]
        ).exit_code
        == 0
    )
    before = geometry_path(data_dir, "Limmat reach").read_text()
    other = polygon_site()
    other["name"] = "Limmat reach"
    second = write(tmp_path, "b.geojson", other)
    result = runner.invoke(
        sites_app, ["import", str(second), "--url", url, "--data-dir", str(data_dir)]
    )
    assert result.exit_code == 2 and "exists with another geometry" in result.output
    assert geometry_path(data_dir, "Limmat reach").read_text() == before
    assert len(scenarios(url)) == 1
    # Under another name it is a second site.
    args = [
        "import",
        str(second),
        "--name",
        "Limmat pond",
        "--url",
        url,
        "--data-dir",
        str(data_dir),
    ]
    assert runner.invoke(sites_app, args).exit_code == 0
    assert len(scenarios(url)) == 2
