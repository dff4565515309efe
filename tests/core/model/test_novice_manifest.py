"""The shipped novice: its manifest describes the file beside it, and its numbers hold."""

from __future__ import annotations

import hashlib

import pytest

from core.learn.novice_manifest import METHOD, NOVICE_TABLE_KEYS
from core.learn.rollout import (
    EvalResult,
    evaluate_overseer_alone,
    evaluate_policy,
    evaluate_random,
    make_env_factory,
)
from core.learn.seeds import EVAL_RIVER_SEEDS, TRAIN_RIVER_SEEDS, EpisodeSpec, novice_eval_specs
from core.model import RiverNetConfig
from core.model.checkpoint import load_checkpoint
from core.model.novice import load_manifest, load_novice, manifest_path, novice_path
from core.overseer.scripted import ScriptedOverseer


def test_manifest_matches_the_shipped_checkpoint() -> None:
    manifest = load_manifest()
    path = novice_path()
    assert manifest_path().parent == path.parent
    assert manifest["checkpoint"] == path.name
    assert manifest["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    ckpt = load_checkpoint(path, expected_config=RiverNetConfig())
    assert ckpt.meta.sha256 == manifest["payload_sha256"]
    assert ckpt.meta.method == METHOD == manifest["method"]
    assert ckpt.net.cfg.to_dict() == manifest["net_config"]
    assert ckpt.meta.hyperparams == manifest["pretrain_config"]
    assert ckpt.meta.hyperparams["seed"] == manifest["seed"]
    assert f"--seed {manifest['seed']}" in manifest["command"]
    assert manifest["wall_seconds"] <= 600, "pretraining must fit in 10 minutes"
    assert load_novice().meta.sha256 == ckpt.meta.sha256
    trained_on = ckpt.meta.data["train_river_seeds"]
    assert trained_on and all(s in TRAIN_RIVER_SEEDS for s in trained_on)


def test_manifest_metrics_show_a_real_novice() -> None:
    metrics = load_manifest()["metrics"]
    specs = [EpisodeSpec(**s) for s in metrics["specs"]]
    assert specs == novice_eval_specs()
    assert all(s.river_seed in EVAL_RIVER_SEEDS for s in specs)
    rows = {r["controller"]: r for r in metrics["table"]}
    assert set(rows) == set(NOVICE_TABLE_KEYS.values())
    novice, rand = rows["novice (sampled)"], rows["random"]
    alone = rows["overseer-alone"]
    # Stored means agree with the stored episodes.
    for key, row in NOVICE_TABLE_KEYS.items():
        episodes = metrics[key]["episodes"]
        assert len(episodes) == 20
        mean = sum(e["total_reward"] for e in episodes) / len(episodes)
        assert rows[row]["mean_reward"] == pytest.approx(mean)
    # Clearly better than random, clearly short of the overseer and of full traversal.
    assert novice["mean_reward"] > 5 * max(rand["mean_reward"], 1.0)
    assert novice["mean_coverage"] > rand["mean_coverage"] + 0.05
    assert novice["mean_coverage"] < 0.6 * alone["mean_coverage"]
    assert novice["mean_coverage"] < 0.5
    # With the overseer deciding, the novice needs help but not all the time.
    hitl = rows["novice + overseer"]
    assert 0.01 < hitl["intervention_rate"] < 0.5
    assert hitl["mean_coverage"] > novice["mean_coverage"]


def _fly(controller: str, specs: list[EpisodeSpec], seed: int) -> EvalResult:
    """The manifest's controllers, flown as ``core.learn.novice_manifest.evaluate_novice`` does."""
    factory = make_env_factory("medium")
    net = load_novice().net
    if controller == "novice_sampled":
        return evaluate_policy(factory, net, specs, greedy=False, seed=seed)
    if controller == "novice_greedy":
        return evaluate_policy(factory, net, specs, greedy=True, seed=seed)
    if controller == "random":
        return evaluate_random(factory, specs, seed=seed)
    if controller == "overseer_alone":
        return evaluate_overseer_alone(factory, specs, seed=seed)
    overseer = ScriptedOverseer(seed=seed)
    return evaluate_policy(factory, net, specs, greedy=False, seed=seed, overseer=overseer)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("controller", list(NOVICE_TABLE_KEYS))
def test_the_manifest_episodes_are_what_the_code_flies(controller: str) -> None:
    # Same seeds, same weights, same pinned torch on CPU: the same flights, exactly (steps,
    # segments, reward, interventions, end reason), not a count within some tolerance.
    manifest = load_manifest()
    stored = manifest["metrics"][controller]["episodes"][:2]
    again = _fly(controller, novice_eval_specs()[:2], manifest["seed"])
    assert [e.to_dict() for e in again.episodes] == stored
