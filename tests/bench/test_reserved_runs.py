"""bench.paper.reserved_runs: the command line and pool the reserved-seed diagnostics share."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bench.paper.product import quick_product_settings
from bench.paper.product_sweep import SweepSeedError
from bench.paper.protocol import quick_settings
from bench.paper.reserved_runs import (
    parse_reserved_run,
    reserved_parser,
    reserved_run,
    run_per_seed,
)


def _args(*argv: str) -> Any:
    return reserved_parser("prog", 3, "episodes").parse_args(list(argv))


def test_a_command_line_becomes_the_run_it_asks_for(tmp_path: Path) -> None:
    run = reserved_run(_args("--seeds", "190-192", "--quick", "--out", str(tmp_path)))
    assert run.seeds == [190, 191, 192] and run.episodes == 3 and run.workers == 2
    assert run.quick and run.out == tmp_path and run.novice.is_file()
    # The quick settings, with no online scenario: the diagnostics fly no sorties.
    assert run.settings.online is None
    assert run.settings.max_steps == quick_settings().max_steps
    assert run.product == quick_product_settings()
    full = reserved_run(_args())
    assert full.seeds == list(range(190, 200)) and not full.quick
    assert full.settings.max_steps > run.settings.max_steps


def test_bad_input_gets_a_reason(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SweepSeedError, match=r"reserved seeds 190\.\.199 only"):
        reserved_run(_args("--seeds", "0-4"))
    with pytest.raises(ValueError, match="--episodes must be >= 4"):
        reserved_run(_args(), min_episodes=4)
    with pytest.raises(ValueError, match="at least 3 seeds"):
        reserved_run(_args("--seeds", "190-191"), min_seeds=3)
    with pytest.raises(ValueError, match="--workers must be >= 1"):
        reserved_run(_args("--workers", "0"))
    with pytest.raises(ValueError, match="first <= last"):
        reserved_run(_args("--seeds", "199-190"))
    with pytest.raises(ValueError, match="is not a checkpoint file"):
        reserved_run(_args("--novice", str(tmp_path / "missing.pt")))
    (tmp_path / "record.json").write_text("{}")
    with pytest.raises(ValueError, match="is a file, not a directory"):
        reserved_run(_args("--out", str(tmp_path / "record.json")))
    p = reserved_parser("prog", 1, "episodes")
    assert parse_reserved_run(p, ["--seeds", "x-y"]) is None
    assert capsys.readouterr().err.startswith("prog: error:")


def test_the_pool_refuses_a_seed_that_is_not_reserved() -> None:
    with pytest.raises(SweepSeedError):
        run_per_seed(dict, [190, 5], 1)
