"""`spar sim` end to end: files written, a summary printed, bad input refused cleanly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from server.cli.sim_command import sim_command

SPAR = Path(sys.executable).with_name("spar")
REPO = Path(__file__).resolve().parents[3]


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command("sim")(sim_command)
    return app


def test_spar_sim_writes_video_map_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [
            str(SPAR),
            "sim",
            "--preset",
            "medium",
            "--seed",
            "0",
            "--policy",
            "scripted",
            "--max-steps",
            "12",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "steps 12" in proc.stdout and "end MaxStepReached" in proc.stdout
    for name in ("fpv.mp4", "topdown.png", "summary.json"):
        assert (out / name).stat().st_size > 1000 or name == "summary.json"
        assert f"wrote {out / name}" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 12 and summary["end_reason"] == "MaxStepReached"
    import imageio.v2 as imageio

    frames = imageio.mimread(str(out / "fpv.mp4"), memtest=False)
    assert len(frames) == 13 and frames[0].shape == (480, 640, 3)


def test_png_format_and_noise(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        _app(),
        [
            "--policy",
            "random",
            "--max-steps",
            "5",
            "--format",
            "png",
            "--noise",
            "0.5",
            "--ic-seed",
            "3",
            "--out",
            str(tmp_path),
        ],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "fpv.png").exists() and (tmp_path / "topdown.png").exists()
    assert "reward" in result.output and "coverage" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--preset", "extreme"], "unknown preset 'extreme'"),
        (["--seed", "-1"], "seeds must be >= 0"),
        (["--ic-seed", "-4"], "seeds must be >= 0"),
        (["--policy", "greedy"], "unknown policy 'greedy'"),
        (["--format", "gif"], "unknown format 'gif'"),
        (["--noise", "2"], "perception_noise"),
        (["--max-steps", "0"], "max_steps"),
    ],
)
def test_bad_input_exits_2_without_traceback(tmp_path: Path, args: list[str], message: str) -> None:
    result = CliRunner().invoke(_app(), [*args, "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "summary.json").exists()


def test_output_path_that_is_a_file_is_refused(tmp_path: Path) -> None:
    blocker = tmp_path / "taken"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(_app(), ["--max-steps", "2", "--out", str(blocker / "run")])
    assert result.exit_code == 2
    assert "cannot create output directory" in result.output
