"""The vehicle simulator's received-command log (``--log``): a path it cannot write is
refused with the reason before anything starts (the log itself is read by the browser
end-to-end test, tests/web/test_mavlink_flight.py)."""

from __future__ import annotations

import pytest

from core.vehicle.sim_cli import main


def test_an_unwritable_log_path_is_refused_with_the_reason(tmp_path, capsys):
    missing = tmp_path / "no-such-dir" / "log.jsonl"
    with pytest.raises(SystemExit) as exit_info:
        main(["--url", "udpout:127.0.0.1:18201", "--log", str(missing), "--no-stdin"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"--log: cannot write {missing}: No such file or directory" in err
