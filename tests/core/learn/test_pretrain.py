"""Novice pretraining: the seed split, a tiny seeded run, `spar pretrain` end to end."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

from core.learn.novice_manifest import METHOD, NOVICE_TABLE_KEYS, file_sha256
from core.learn.pretrain import PretrainConfig, PretrainConfigError, pretrain
from core.learn.rollout import make_env_factory
from core.learn.seeds import (
    EVAL_RIVER_SEEDS,
    TRAIN_RIVER_SEEDS,
    SeedSplitError,
    check_split,
    check_train_seeds,
    novice_eval_specs,
    train_river_seed,
)
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import load_checkpoint
from server.cli.pretrain_command import pretrain_command


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command("pretrain")(pretrain_command)
    app.command("unused")(lambda: None)  # two commands keep the sub-command name required
    return app


def test_training_and_evaluation_rivers_are_disjoint() -> None:
    check_split()
    assert not set(EVAL_RIVER_SEEDS) & {train_river_seed(s, k) for s in range(5) for k in range(50)}
    assert all(train_river_seed(3, k) in TRAIN_RIVER_SEEDS for k in range(100))
    with pytest.raises(SeedSplitError, match="evaluation seed"):
        check_train_seeds([10_000, 7])
    specs = novice_eval_specs()
    assert len(specs) == 20 and len(set(specs)) == 20
    assert all(s.river_seed in EVAL_RIVER_SEEDS for s in specs)
    assert all(r in TRAIN_RIVER_SEEDS for r in PretrainConfig().train_river_seeds())


def _tiny(seed: int = 0) -> PretrainConfig:
    return PretrainConfig(
        seed=seed, iterations=1, episodes_per_iteration=2, n_train_rivers=1, max_steps=30
    )


def test_pretrain_is_seeded_and_leaves_the_callers_torch_state() -> None:
    factory = make_env_factory("medium", max_steps=30)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    threads = torch.get_num_threads()
    seen = []
    a = pretrain(
        _tiny(), progress=False, env_factory=factory, on_iteration=lambda s, n: seen.append(s)
    )
    # The run leaves the caller's global torch state as it found it.
    assert torch.equal(torch.random.get_rng_state(), before)
    assert torch.get_num_threads() == threads
    b = pretrain(_tiny(), progress=False, env_factory=factory)
    c = pretrain(_tiny(seed=1), progress=False, env_factory=factory)
    assert len(seen) == 1 and seen[0].iteration == 0
    assert np.isfinite([seen[0].policy_loss, seen[0].value_loss, seen[0].reward_loss]).all()
    sa, sb, sc = a.net.state_dict(), b.net.state_dict(), c.net.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    assert a.stop_reason == "iterations (1)" and a.net.cfg == RiverNetConfig()


def _reward_head(net: RiverNet) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.reward_head.parameters()]


def test_pretrain_trains_the_reward_head_only_through_its_loss() -> None:
    # Only the reward loss reaches R_phi: without it (reward_coef=0) the head keeps its
    # initial weights, with it the head has moved. The initial weights are those of a net
    # built right after seeding torch with the run's seed, as pretrain() does.
    factory = make_env_factory("medium", max_steps=30)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        initial = _reward_head(RiverNet(RiverNetConfig()))
    trained = pretrain(_tiny(), progress=False, env_factory=factory)
    without = pretrain(replace(_tiny(), reward_coef=0.0), progress=False, env_factory=factory)
    assert all(torch.equal(w, i) for w, i in zip(_reward_head(without.net), initial, strict=True))
    moved = [not torch.equal(t, i) for t, i in zip(_reward_head(trained.net), initial, strict=True)]
    assert all(moved)
    assert trained.history[0].reward_loss > 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"seed": -1},
        {"iterations": 0},
        {"max_minutes": 0.0},
        {"gamma": 1.5},
        {"target_coverage": 0.0},
        {"preset": "lunar"},
        {"episodes_per_iteration": True},
    ],
)
def test_bad_pretrain_config_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(PretrainConfigError):
        PretrainConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.timeout(120)
def test_spar_pretrain_one_iteration_writes_checkpoint_and_manifest(tmp_path: Path) -> None:
    out = tmp_path / "nested" / "novice.pt"
    args = ["pretrain", "--out", str(out), "--seed", "0", "--iterations", "1"]
    args += ["--episodes-per-iteration", "2", "--eval-ics", "2", "--max-steps", "30"]
    result = CliRunner().invoke(_app(), [*args, "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "novice (sampled)" in result.output and "overseer-alone" in result.output
    ckpt = load_checkpoint(out, expected_config=RiverNetConfig())
    assert ckpt.meta.method == METHOD
    assert ckpt.meta.hyperparams["seed"] == 0 and ckpt.meta.hyperparams["iterations"] == 1
    manifest = json.loads(out.with_suffix(".json").read_text())
    assert manifest["sha256"] == file_sha256(out)
    assert manifest["payload_sha256"] == ckpt.meta.sha256
    assert manifest["seed"] == 0 and manifest["iterations_run"] == 1
    assert manifest["command"].startswith("spar pretrain --out")
    assert manifest["wall_seconds"] >= manifest["train_seconds"] > 0
    rows = {r["controller"]: r for r in manifest["metrics"]["table"]}
    assert set(rows) == set(NOVICE_TABLE_KEYS.values())
    # The overseer really supervised the HITL row: its rate is the stored episodes' own and
    # a one-iteration novice gets overridden; the other controllers fly alone.
    hitl = manifest["metrics"]["novice_with_overseer"]["episodes"]
    overrides, steps = sum(e["interventions"] for e in hitl), sum(e["steps"] for e in hitl)
    assert rows["novice + overseer"]["intervention_rate"] == pytest.approx(overrides / steps)
    assert overrides > 0
    assert [rows[name]["intervention_rate"] for name in ("random", "novice (sampled)")] == [0, 0]
    assert manifest["metrics"]["overseer_alone"]["n_episodes"] == 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seed", "-3"], "--seed must be >= 0"),
        (["--iterations", "0"], "iterations must be a positive integer"),
        (["--eval-ics", "21"], "--eval-ics"),
    ],
)
def test_spar_pretrain_bad_numbers_exit_2(tmp_path: Path, extra: list[str], message: str) -> None:
    result = CliRunner().invoke(_app(), ["pretrain", "--out", str(tmp_path / "n.pt"), *extra])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "n.pt").exists()


def test_spar_pretrain_unwritable_out_exits_2(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    for out, message in [
        (blocker / "n.pt", "cannot create the output directory"),
        (tmp_path, "must name a .pt file"),
        (tmp_path / "n.txt", "must name a .pt file"),
    ]:
        result = CliRunner().invoke(_app(), ["pretrain", "--out", str(out), "--iterations", "1"])
        assert result.exit_code == 2, result.output
        assert message in result.output
        assert "Traceback" not in result.output
