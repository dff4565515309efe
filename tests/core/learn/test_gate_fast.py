"""The online fast check admits the weights it replaces and refuses each kind of bad
candidate: non-finite, another encoder, diverged, unlearning its labels, crashing."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from core.learn.gate_fast import (
    FastCheckError,
    FastCheckSettings,
    ScreenCache,
    SortieStates,
    fast_check,
    screen_specs,
)
from core.learn.rollout import make_env_factory
from core.model import RiverNet
from core.model.checkpoint import load_checkpoint

NOVICE = Path(__file__).resolve().parents[3] / "core" / "model" / "novice" / "novice.pt"
# Small and quick: two 30-step paired episodes; the divergence bound left wide where a test
# is about another check.
SMALL = FastCheckSettings(screen_rivers=2, screen_ics=1, screen_steps=30, max_extra_violations=0)
WIDE_KL = FastCheckSettings(
    screen_rivers=2, screen_ics=1, screen_steps=30, max_extra_violations=0, max_mean_kl=1e6
)


@pytest.fixture(scope="module")
def novice() -> RiverNet:
    net, _ = load_checkpoint(NOVICE)
    return net


@pytest.fixture(scope="module")
def factory():
    return make_env_factory("medium")


@pytest.fixture(scope="module")
def states(novice: RiverNet) -> SortieStates:
    """60 states of a seeded patch-grid sequence through the novice's GRU; every 4th step
    labelled 'up, no-op, forward, no-op'."""
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.integers(0, 2, (1, 60, 256)), dtype=torch.float32)
    prev = torch.ones((1, 60, 4), dtype=torch.long)
    with torch.no_grad():
        z, _ = novice.encode(obs, prev)
    labelled = np.arange(60) % 4 == 0
    human = np.tile(np.array([0, 1, 0, 1]), (60, 1))
    return SortieStates(z[0].numpy(), labelled, human)


def _last_layer(net: RiverNet) -> torch.nn.Linear:
    return [m for m in net.policy_head.modules() if isinstance(m, torch.nn.Linear)][-1]


def _check(candidate, novice, states, factory, settings, losses=(1.0, 0.9)):
    return fast_check(
        candidate=candidate,
        loss_per_epoch=list(losses),
        parent=novice,
        parent_sha256="p" * 64,
        flying=novice,
        states=states,
        env_factory=factory,
        specs=screen_specs(settings),
        settings=settings,
        cache=ScreenCache(),
    )


def _names_failed(report) -> list[str]:
    return [c.name for c in report.checks if not c.passed]


def test_the_weights_it_replaces_pass_every_check(novice, states, factory):
    report = _check(copy.deepcopy(novice), novice, states, factory, SMALL)
    assert report.passed, report.failures
    names = [c.name for c in report.checks]
    assert names == [
        "losses_finite",
        "weights_finite",
        "architecture",
        "encoder_unchanged",
        "divergence",
        "labels_learned",
        "screen_safety",
    ]
    assert report.figures["mean_kl"] == pytest.approx(0.0, abs=1e-6)
    assert report.figures["screen_episodes"] == 2


def test_a_candidate_that_climbs_out_of_the_volume_is_refused_by_the_screen(
    novice, states, factory
):
    bad = copy.deepcopy(novice)
    with torch.no_grad():
        _last_layer(bad).bias[0] += 8.0  # the vertical branch's 'up' on every state
    report = _check(bad, novice, states, factory, WIDE_KL)
    assert _names_failed(report) == ["screen_safety"], report.failures
    assert report.figures["screen_violations_candidate"] == 2
    assert report.figures["screen_violations_parent"] == 0
    # Its divergence is within the default bound (about log 1/p(up) nats): only the
    # flights show that it climbs out.
    assert report.figures["mean_kl"] < FastCheckSettings().max_mean_kl


def test_non_finite_losses_or_weights_are_refused_without_a_flight(novice, states, factory):
    nan_loss = _check(copy.deepcopy(novice), novice, states, factory, SMALL, losses=(1.0, math.nan))
    assert _names_failed(nan_loss) == ["losses_finite"]
    nan_weights = copy.deepcopy(novice)
    with torch.no_grad():
        _last_layer(nan_weights).weight[0, 0] = float("nan")
    report = _check(nan_weights, novice, states, factory, SMALL)
    assert "weights_finite" in _names_failed(report)
    assert "screen_candidate" not in report.seconds  # never flown


def test_a_diverged_but_finite_head_is_refused(novice, states, factory):
    blown = copy.deepcopy(novice)
    layer, gen = _last_layer(blown), torch.Generator().manual_seed(0)
    with torch.no_grad():  # an update that threw the head far from its parent
        layer.weight.add_(5.0 * torch.randn(layer.weight.shape, generator=gen))
    report = _check(blown, novice, states, factory, SMALL)
    assert _names_failed(report)[0] == "divergence"
    assert "screen_candidate" not in report.seconds  # never flown
    assert report.figures["mean_kl"] > SMALL.max_mean_kl


def test_another_encoder_is_refused_its_hidden_state_would_not_carry_over(novice, states, factory):
    other = copy.deepcopy(novice)
    with torch.no_grad():
        next(other.encoder.parameters()).add_(1e-3)
    assert _names_failed(_check(other, novice, states, factory, SMALL)) == ["encoder_unchanged"]


def test_a_candidate_that_unlearns_the_sorties_labels_is_refused(novice, states, factory):
    unlearned = copy.deepcopy(novice)
    with torch.no_grad():
        _last_layer(unlearned).bias[0] -= 3.0  # away from 'up', the labels' vertical choice
    report = _check(unlearned, novice, states, factory, WIDE_KL)
    assert "labels_learned" in _names_failed(report)
    assert report.figures["label_logp_candidate"] < report.figures["label_logp_parent"]


def test_settings_out_of_range_are_refused():
    with pytest.raises(FastCheckError, match="screen_steps"):
        FastCheckSettings(screen_steps=0)
    with pytest.raises(FastCheckError, match="max_mean_kl"):
        FastCheckSettings(max_mean_kl=math.inf)
    with pytest.raises(FastCheckError, match="gate rivers"):
        screen_specs(FastCheckSettings(screen_rivers=3), exclude_rivers=range(900, 998))
