from __future__ import annotations

from typer.testing import CliRunner

from server.cli.db_command import db_app
from storage.dataset import build_buffer
from storage.db import make_engine, make_sessionmaker
from storage.fleet import get_or_create_vehicle
from storage.migrate import head_revision
from storage.recorder import SortieRecorder
from tests.storage.rollouts import record_rollout, synthetic_rollout
from tests.storage.test_dataset import assert_same_buffer

runner = CliRunner()


def test_upgrade_current_and_check(empty_db_url):
    result = runner.invoke(db_app, ["check", "--url", empty_db_url])
    assert result.exit_code == 1 and "run `spar db upgrade`" in result.output
    result = runner.invoke(db_app, ["upgrade", "--url", empty_db_url])
    assert result.exit_code == 0, result.output
    assert f"upgraded from empty to {head_revision()}" in result.output
    result = runner.invoke(db_app, ["current", "--url", empty_db_url])
    assert result.exit_code == 0 and "up to date" in result.output
    assert runner.invoke(db_app, ["check", "--url", empty_db_url]).exit_code == 0


def test_default_url_is_sqlite_in_the_data_dir(tmp_path, monkeypatch):
    monkeypatch.delenv("SPAR_DATABASE_URL", raising=False)
    result = runner.invoke(db_app, ["upgrade", "--data-dir", str(tmp_path / "d")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "d" / "spar.db").is_file()


def test_bad_or_unreachable_databases_exit_2_without_a_traceback(tmp_path):
    for url in ("garbage", "mysql://x@localhost/db", "postgresql://u@127.0.0.1:1/x"):
        result = runner.invoke(db_app, ["upgrade", "--url", url])
        assert result.exit_code == 2, (url, result.output)
        assert "error:" in result.output and "Traceback" not in result.output
    missing = f"sqlite:///{tmp_path / 'nope.db'}"
    result = runner.invoke(db_app, ["current", "--url", missing])
    assert result.exit_code == 1 and "no database" in result.output
    assert not (tmp_path / "nope.db").exists()


def test_export_then_import_through_the_cli(tmp_path):
    src_dir, dst_dir = tmp_path / "src", tmp_path / "dst"
    for d in (src_dir, dst_dir):
        assert runner.invoke(db_app, ["upgrade", "--data-dir", str(d)]).exit_code == 0
    src_url, dst_url = (f"sqlite:///{d / 'spar.db'}" for d in (src_dir, dst_dir))
    engine = make_engine(src_url)
    with make_sessionmaker(engine)() as session:
        vehicle = get_or_create_vehicle(session, name="sim-1")
        ids = [
            record_rollout(SortieRecorder(engine), synthetic_rollout(seed=s), vehicle_id=vehicle.id)
            for s in (1, 2)
        ]
        want = build_buffer(session, ids)
    engine.dispose()
    out = tmp_path / "export"
    args = ["export", "--sorties", ",".join(map(str, ids)), "--out", str(out)]
    result = runner.invoke(db_app, [*args, "--data-dir", str(src_dir), "--url", src_url])
    assert result.exit_code == 0, result.output
    result = runner.invoke(
        db_app, ["import", str(out), "--data-dir", str(dst_dir), "--url", dst_url]
    )
    assert result.exit_code == 0, result.output
    engine = make_engine(dst_url)
    with make_sessionmaker(engine)() as session:
        assert_same_buffer(build_buffer(session, [1, 2]), want)
    engine.dispose()
    bad = runner.invoke(
        db_app, ["export", "--sorties", "1,x", "--out", str(tmp_path / "o2"), "--url", src_url]
    )
    assert bad.exit_code == 2 and "comma-separated" in bad.output
    again = runner.invoke(db_app, [*args, "--url", src_url])
    assert again.exit_code == 2 and "not empty" in again.output


def test_ids_past_64_bits_are_refused_with_a_message_not_a_driver_overflow(tmp_path):
    from server.cli.users_command import users_app

    data_dir = str(tmp_path / "d")
    assert runner.invoke(db_app, ["upgrade", "--data-dir", data_dir]).exit_code == 0
    huge = str(2**64)
    export = runner.invoke(
        db_app, ["export", "--sorties", huge, "--out", str(tmp_path / "o"), "--data-dir", data_dir]
    )
    assert export.exit_code == 2, export.output
    assert "between 1 and 9223372036854775807" in export.output
    assert not isinstance(export.exception, OverflowError)
    revoke = runner.invoke(users_app, ["revoke-token", huge, "--data-dir", data_dir])
    assert revoke.exit_code == 2, revoke.output
    assert "9223372036854775807" in revoke.output
    assert not isinstance(revoke.exception, OverflowError)
