"""`spar sim` end to end: files written, a summary printed, bad input refused cleanly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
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


def _png_run(out: Path, noise: str) -> np.ndarray:
    args = ["--policy", "random", "--max-steps", "5", "--format", "png", "--ic-seed", "3"]
    result = CliRunner().invoke(_app(), [*args, "--noise", noise, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "fpv.png").exists() and (out / "topdown.png").exists()
    assert "reward" in result.output and "coverage" in result.output
    assert json.loads((out / "summary.json").read_text())["noise"] == float(noise)
    import imageio.v3 as iio

    return np.asarray(iio.imread(out / "fpv.png"))


def test_png_format_and_noise(tmp_path: Path) -> None:
    # The FPV strip overlays the mask the policy saw: --noise must corrupt it (seeded),
    # while the random pilot flies the same path whatever it sees.
    noisy = _png_run(tmp_path / "noisy", "0.5")
    again = _png_run(tmp_path / "again", "0.5")
    clean = _png_run(tmp_path / "clean", "0")
    np.testing.assert_array_equal(noisy, again)
    assert noisy.shape == clean.shape
    assert np.mean(noisy != clean) > 0.001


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


# ---------------------------------------------------------------- learned policy + overseer
def _sim(tmp_path: Path, *args: str) -> tuple[int, str]:
    result = CliRunner().invoke(_app(), [*args, "--out", str(tmp_path)])
    return result.exit_code, result.output


def test_novice_under_scripted_overseer_writes_hitl_outputs(tmp_path: Path) -> None:
    # IC seed 0 of medium river 0 meets its first override at step 66.
    code, output = _sim(
        tmp_path, "--policy", "novice", "--overseer", "scripted", "--max-steps", "70"
    )
    assert code == 0, output
    assert "interventions" in output and "wrote" in output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["policy"] == "novice" and summary["overseer"] == "scripted"
    assert summary["steps"] == 70 and summary["interventions"] >= 1
    assert summary["intervention_rate"] == pytest.approx(summary["interventions"] / 70)
    assert f"interventions {summary['interventions']}" in output
    assert (tmp_path / "topdown.png").stat().st_size > 1000
    import imageio.v3 as iio

    frame = iio.imread(tmp_path / "fpv.mp4", index=66)  # the override: framed in red
    assert frame.shape == (480, 640, 3)
    edge = frame[1:4, 100:540].reshape(-1, 3).mean(axis=0)
    assert edge[0] > 180 and edge[1] < 140, edge


def test_same_arguments_fly_the_same_episode(tmp_path: Path) -> None:
    args = ("--policy", "novice", "--overseer", "scripted", "--max-steps", "15", "--format", "png")
    summaries = []
    for run in ("a", "b"):
        code, output = _sim(tmp_path / run, *args, "--ic-seed", "2")
        assert code == 0, output
        summaries.append((tmp_path / run / "summary.json").read_text())
    assert summaries[0] == summaries[1]


def test_checkpoint_file_flies_greedy(tmp_path: Path) -> None:
    from core.model.checkpoint import save_checkpoint
    from core.model.novice import load_novice

    net, meta = load_novice()
    sha = save_checkpoint(tmp_path / "mine.pt", net, meta)
    code, output = _sim(
        tmp_path / "run", "--checkpoint", str(tmp_path / "mine.pt"), "--greedy", "--max-steps", "5"
    )
    assert code == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["policy"] == "checkpoint" and summary["checkpoint_sha256"] == sha
    assert summary["overseer"] == "none" and summary["greedy"] is True
    assert summary["interventions"] == 0


@pytest.mark.parametrize("content", [None, b"just some text\n", b"SPAR-CKPT 1\nshort\n"])
def test_bad_checkpoint_exits_2_with_message(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "model.pt"
    if content is not None:
        path.write_bytes(content)
    code, output = _sim(tmp_path / "run", "--checkpoint", str(path), "--overseer", "scripted")
    assert code == 2
    assert "error: " in output and str(path) in output
    assert "Traceback" not in output
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "random", "--overseer", "scripted"], "supervises a learned policy"),
        (["--overseer", "scripted"], "supervises a learned policy"),
        (["--policy", "novice", "--overseer", "human"], "unknown overseer 'human'"),
        (["--policy", "scripted", "--greedy"], "--greedy applies to a learned policy"),
        (["--policy", "novice", "--checkpoint", "x.pt"], "drop --policy novice"),
    ],
)
def test_overseer_and_policy_mismatch_exits_2(
    tmp_path: Path, args: list[str], message: str
) -> None:
    code, output = _sim(tmp_path, *args)
    assert code == 2
    assert message in output and "Traceback" not in output
    assert not (tmp_path / "summary.json").exists()
