"""`spar bench paper` and `python -m bench.paper`: argument validation before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
import typer
from typer.testing import CliRunner

from bench.paper.run import main
from core.model import RiverNet
from core.model.checkpoint import CheckpointMeta, save_checkpoint
from server.cli import bench_command

REPO = Path(__file__).resolve().parents[2]
SPAR = Path(sys.executable).with_name("spar")


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    torch.manual_seed(0)
    path = tmp_path / "net.pt"
    save_checkpoint(path, RiverNet(), CheckpointMeta(created_at="fixed"))
    return path


def _spar(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SPAR), "bench", "paper", *args], capture_output=True, text=True, cwd=REPO, timeout=120
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--methods", "SPAR-H,PPO"], "unknown method 'PPO'"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--methods", ","], "--methods is empty"),
        (["--overseer-mistake-rate", "1.5"], "--overseer-mistake-rate must be in [0, 1]"),
        (["--overseer-mistake-rate", "-0.1"], "--overseer-mistake-rate must be in [0, 1]"),
        (["--overseer-mistake-rate", "nan"], "--overseer-mistake-rate must be in [0, 1]"),
        (["--first-seed", "188"], "reserved for choosing"),
        (["--overseer-models", "lazy"], "--overseer-models must name some of"),
        (["--further-seeds", "-1"], "--further-seeds must be >= 0"),
        (["--sweep", "--first-seed", "3"], "reserved seeds 190..199 only"),
        (["--first-seed", "198", "--further-seeds", "0"], "seeds must lie in [0, 200)"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(args, message, checkpoint, tmp_path, capsys):
    out = tmp_path / "out"
    code = main([*args, "--novice", str(checkpoint), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert not out.exists()  # nothing ran


def test_missing_or_corrupt_checkpoint_is_refused(tmp_path, capsys):
    assert main(["--novice", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "o")]) == 2
    assert "novice checkpoint not found" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["--novice", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "novice checkpoint unusable" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_spar_cli_passes_arguments_and_exit_code_through(tmp_path):
    res = _spar("--methods", "NOPE", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert "unknown method 'NOPE'" in res.stderr
    assert "Traceback" not in res.stderr
    res = _spar("--seeds", "0", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "--seeds must be >= 1" in res.stderr
    res = _spar("--novice", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "not found" in res.stderr
    assert not (tmp_path / "o").exists()


def test_spar_cli_help_is_the_scripts():
    res = _spar("--help")
    assert res.returncode == 0
    assert "--seeds" in res.stdout and "--quick" in res.stdout


def test_missing_bench_checkout_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_command, "_CHECKOUT_ROOT", tmp_path)
    cli = typer.Typer()
    cli.add_typer(bench_command.bench_app)
    res = CliRunner().invoke(cli, ["bench", "paper", "--quick"])
    assert res.exit_code == 2
    assert "source checkout" in res.output


def test_relative_paths_mean_the_callers_directory(checkpoint, monkeypatch):
    from bench.paper.run_args import build_parser, validate

    monkeypatch.setenv(bench_command.CALLER_CWD_ENV, str(checkpoint.parent))
    args = validate(build_parser().parse_args(["--novice", checkpoint.name, "--out", "o"]))
    assert args.novice == checkpoint.parent / checkpoint.name
    assert args.out == checkpoint.parent / "o"
    monkeypatch.delenv(bench_command.CALLER_CWD_ENV)
    args = validate(build_parser().parse_args(["--novice", str(checkpoint), "--out", "o"]))
    assert args.out == Path("o")


def test_unknown_mistake_kind_is_refused_by_argparse(checkpoint, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["--overseer-mistake-kind", "sloppy", "--novice", str(checkpoint), "--out", str(out)])
    assert exc.value.code == 2
    assert "--overseer-mistake-kind" in capsys.readouterr().err
    assert not out.exists()


class _StopError(Exception):
    pass


def test_mistake_options_reach_the_recorded_settings(checkpoint, tmp_path, monkeypatch):
    from bench.paper import run

    seen = []

    def fake_run_protocol(args, settings, retrain_config, best=None, product_out=None):
        seen.append(settings)
        raise _StopError  # no work: only what main hands the protocol matters here

    monkeypatch.setattr(run, "run_protocol", fake_run_protocol)
    monkeypatch.setattr(run, "_init_worker", lambda: None)  # keep this process's torch setup
    base = ["--quick", "--novice", str(checkpoint), "--out", str(tmp_path / "o")]
    with pytest.raises(_StopError):
        main(base)
    with pytest.raises(_StopError):
        main([*base, "--overseer-mistake-rate", "0.25", "--overseer-mistake-kind", "random"])
    default, imperfect = (s.to_dict() for s in seen)
    assert default["overseer_mistake_rate"] == 0.0
    assert default["overseer_mistake_kind"] == "either"  # OverseerConfig's default
    assert imperfect["overseer_mistake_rate"] == 0.25
    assert imperfect["overseer_mistake_kind"] == "random"
    cfg = seen[1].overseer_config()
    assert (cfg.mistake_rate, cfg.mistake_kind) == (0.25, "random")


def test_the_protocol_gets_each_paper_methods_best_swept_config(checkpoint, tmp_path, monkeypatch):
    import json
    from dataclasses import replace

    from bench.paper import run
    from core.learn import RetrainConfig

    seen = []

    def fake_run_protocol(args, settings, retrain_config, best=None, product_out=None):
        seen.append(best)
        raise _StopError

    monkeypatch.setattr(run, "run_protocol", fake_run_protocol)
    monkeypatch.setattr(run, "_init_worker", lambda: None)
    out = tmp_path / "o"
    out.mkdir()
    best = {
        "IWR": {"label": "50 steps, lr 0.003", "steps_per_epoch": 5, "lr": 3e-3, "mean": 2.0},
        "COACH": {"label": "10 steps, lr 0.0003", "steps_per_epoch": 1, "lr": 3e-4, "mean": 1.0},
        "SPAR-HA": {"label": "200 steps", "steps_per_epoch": 20, "lr": 3e-4, "mean": 3.0},
    }
    (out / "sweep.json").write_text(json.dumps({"best": best}))
    with pytest.raises(_StopError):
        main(["--quick", "--novice", str(checkpoint), "--out", str(out)])
    # COACH's best is its literal budget (the same run); the product default keeps its own.
    assert seen == [{"IWR": replace(RetrainConfig(), steps_per_epoch=5, lr=3e-3)}]


def test_default_names_the_product_default_and_reported_seeds_avoid_the_reserved(checkpoint):
    from bench.paper.run_args import build_parser, validate
    from bench.paper.seeding import RESERVED_SEEDS

    ns = build_parser().parse_args(
        ["--methods", "IWR,default,SPAR-HA", "--novice", str(checkpoint)]
    )
    args = validate(ns)
    assert args.methods == ["IWR", "SPAR-Q", "SPAR-HA"]  # default = SPAR-Q (issue 19)
    assert args.seeds == [0, 1, 2, 3, 4] and args.further_seeds == [5, 6, 7, 8, 9]
    assert not set(args.seeds + args.further_seeds) & set(RESERVED_SEEDS)
    sweep = validate(
        build_parser().parse_args(["--sweep", "--seeds", "3", "--novice", str(checkpoint)])
    )
    assert sweep.seeds == [190, 191, 192] and sweep.further_seeds == []


def test_methods_per_overseer_model_follow_the_settings():
    from bench.paper.protocol import ProtocolSettings, methods_for

    run = ["SPAR-H", "SPAR-P", "IWR", "SPAR-HA"]
    settings = ProtocolSettings(model_methods=(("attentive", ("IWR", "SPAR-HA", "COACH")),))
    assert methods_for("conservative", run, settings) == run
    assert methods_for("attentive", run, settings) == ["IWR", "SPAR-HA"]
