"""The validation gate as a judge: the product's full gate, against the shipped novice.

Four deliberately broken candidates (always up, always hold, random weights, the
novice's mirror image) must fail it; a candidate retrained on good HITL data must pass;
the reference must fly the gate's episodes as well as it flies the benchmark's held-out
ICs; and the report must state its test and its power.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch

from core.learn.gate_settings import FULL_GATE
from core.learn.rollout import EnvFactory, make_env_factory
from core.learn.validation_gate import GateReport, run_gate
from core.model import RiverNet
from core.model.checkpoint import Checkpoint, CheckpointMeta, load_checkpoint, save_checkpoint
from tests.core.learn.broken_policies import BROKEN

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[3]
NOVICE = REPO / "core" / "model" / "novice" / "novice.pt"
PAPER_RESULTS = REPO / "bench" / "results" / "paper" / "results.json"
STRUCTURAL = ["losses_finite", "weights_finite", "hash", "architecture"]


@pytest.fixture(scope="module")
def novice() -> Checkpoint:
    torch.set_num_threads(1)
    loaded = load_checkpoint(NOVICE)
    loaded.net.eval()
    return loaded


@pytest.fixture(scope="module")
def flights() -> tuple[EnvFactory, dict[Any, Any]]:
    """One env factory and one flight cache for the module: the novice flies once."""
    return make_env_factory(FULL_GATE.preset), {}


def _gate(
    net: RiverNet,
    novice: Checkpoint,
    flights: tuple[EnvFactory, dict[Any, Any]],
    path: Path,
    losses: list[float] | None = None,
) -> GateReport:
    sha = save_checkpoint(path, net, CheckpointMeta(method="candidate"))
    factory, cache = flights
    assert novice.meta.sha256 is not None
    return run_gate(
        candidate_path=path,
        candidate_sha256=sha,
        loss_per_epoch=losses or [1.0],
        active=novice.net,
        active_sha256=novice.meta.sha256,
        env_factory=factory,
        settings=FULL_GATE,
        cache=cache,
    )


@pytest.mark.parametrize("broken", sorted(BROKEN))
def test_a_broken_candidate_fails_the_gate_on_its_flights(broken, novice, flights, tmp_path):
    report = _gate(BROKEN[broken](novice.net), novice, flights, tmp_path / f"{broken}.pt")
    checks = {c.name: c.passed for c in report.checks}
    assert all(checks[name] for name in STRUCTURAL), report.failures  # the flights caught it
    assert not report.passed, report.to_dict()["simulated"]
    assert any(f.startswith("simulated_reward: ") for f in report.failures), report.failures


def test_the_reference_flies_the_gate_as_it_flies_the_benchmark(novice, flights):
    """Sampled, as the sorties and the benchmark fly: the novice's mean over the gate's
    episodes lies in the benchmark's CI95 for it on held-out ICs. Greedy flights (the old
    gate's) fall far below it: the novice's argmax drifts out of the corridor."""
    from core.learn.gate_settings import gate_specs
    from core.learn.validation_gate import fly_specs, reference_flights

    held_out = json.loads(PAPER_RESULTS.read_text())["by_overseer"]["conservative"]["heldout"]
    low, high = held_out["novice"]["ci95"]
    factory, cache = flights
    specs = gate_specs(FULL_GATE)
    assert novice.meta.sha256 is not None
    sampled = reference_flights(factory, novice.net, novice.meta.sha256, specs, FULL_GATE, cache)
    assert low <= sampled.mean_reward <= high, (sampled.mean_reward, low, high)
    from dataclasses import replace

    greedy = fly_specs(factory, novice.net, specs[:48], replace(FULL_GATE, greedy=True), "greedy")
    assert greedy.mean_reward < low


def test_the_reference_against_itself_passes_on_identical_pairs(novice, flights, tmp_path):
    """The same IC and the same sampling stream for both: the novice's copy flies exactly
    the reference's episodes, so every paired difference is zero."""
    report = _gate(novice.net, novice, flights, tmp_path / "copy.pt")
    assert report.passed and not report.decisive, report.failures
    sim = report.simulated
    assert sim is not None and sim["episodes"] == FULL_GATE.n_episodes
    final = sim["looks"][-1]
    assert final["reward"]["mean_difference"] == 0.0 and final["reward"]["sd_difference"] == 0.0
    assert final["safety"]["candidate_only"] == final["safety"]["reference_only"] == 0
    assert sim["candidate"] == sim["active"]


def test_the_report_states_its_test_looks_and_power(novice, flights, tmp_path):
    from core.learn.gate_verdicts import TEST_DESCRIPTION

    report = _gate(BROKEN["always_up"](novice.net), novice, flights, tmp_path / "up.pt")
    sim = report.simulated
    assert sim is not None and sim["test"] == TEST_DESCRIPTION
    assert sim["decision"] == "fail" and sim["stopped_at_look"] == 1  # decisive: no more flights
    assert sim["episodes"] == len(report.settings["specs"]) // FULL_GATE.looks
    assert sim["candidate"]["end_reasons"] == {"OutOfVolumeVertical": sim["episodes"]}
    power = sim["power"]
    assert power["drop"] == 0.2 and power["power"] >= 0.8 and power["false_failure"] < 0.1
    look = sim["looks"][0]
    assert look["reward"]["p_worse"] < FULL_GATE.interim_alpha
    assert sim["floors"]["reward"] == pytest.approx(0.8 * sim["active"]["mean_reward"])
    assert "p(worse)" in report.failures[0] and "look 1 of 3" in report.failures[0]


def test_a_candidate_retrained_on_good_data_passes(novice, flights, tmp_path):
    """Five HITL episodes of the scripted overseer on a river the gate never flies, the
    product default retraining after each one (the online loop's order)."""
    from core.buffer import HitlBuffer
    from core.learn.product_default import product_default
    from core.learn.retrain import retrain
    from core.overseer.scripted import ScriptedOverseer
    from core.runner import ScriptedDecider, fly_episode, sim_rig
    from core.sim import RiverConfig, RiverEnv

    env = RiverEnv(RiverConfig(preset="medium", river_seed=100))
    method, config = product_default()
    buffer, current, losses = HitlBuffer(), novice, [0.0]
    for k in range(5):
        rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=k), env), ic_seed=k)
        buffer.append_episode(list(fly_episode(rig, current.net, seed=k).history))
        current, stats = retrain(current, buffer, method, config)
        losses = stats.loss_per_epoch
    report = _gate(current.net, novice, flights, tmp_path / "good.pt", losses)
    assert report.passed, report.failures
    sim = report.simulated
    assert sim is not None and sim["candidate"]["mean_reward"] > sim["active"]["mean_reward"]
