from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from core.actions import NOOP
from core.model import RiverNet
from core.model.config import RiverNetConfig
from core.overseer.scripted import ScriptedOverseer
from core.runner import (
    Decision,
    DecisionOrigin,
    GroundTruthSegmenter,
    Held,
    Hold,
    LoopObserver,
    LoopStateError,
    PolicySlot,
    ScriptedDecider,
    SimVehicle,
    StepLoop,
    Stepped,
    SwapRefusedError,
    Unreviewed,
)


class Journal:
    """Records the order of record and execute calls around a SimVehicle."""

    def __init__(self, vehicle: SimVehicle) -> None:
        self.vehicle = vehicle
        self.events: list[tuple[str, int]] = []

    def record(self, step) -> None:
        # The vehicle has not moved yet: the env's step counter is still at step.t.
        assert self.vehicle.env.current_info()["step"] == step.t
        self.events.append(("record", step.t))


class ScriptedHolds:
    """Holds every step once, then approves it."""

    def __init__(self) -> None:
        self.seen: list[int] = []

    def decide(self, request):
        self.seen.append(request.t)
        if self.seen.count(request.t) == 1:
            return Hold("test hold")
        return Decision(origin=DecisionOrigin.HUMAN, decided_by=7)


def make_loop(env, net, decider=None, sink=None, observers=(), seed=0):
    vehicle = SimVehicle(env)
    frame = vehicle.start(ic_seed=2)
    loop = StepLoop(
        frames=vehicle,
        segmenter=GroundTruthSegmenter(),
        policy=PolicySlot(net, checkpoint_id=1),
        decider=decider or Unreviewed(),
        vehicle=vehicle,
        sink=sink,
        observers=list(observers),
        seed=seed,
    )
    loop.start(frame)
    return loop, vehicle


def test_the_record_is_made_before_the_vehicle_moves(env, novice):
    vehicle = SimVehicle(env)
    journal = Journal(vehicle)
    frame = vehicle.start(ic_seed=2)
    loop = StepLoop(
        frames=vehicle,
        segmenter=GroundTruthSegmenter(),
        policy=PolicySlot(novice),
        decider=ScriptedDecider(ScriptedOverseer(seed=1), env),
        vehicle=vehicle,
        sink=journal,
    )
    loop.start(frame)
    steps = loop.run(max_steps=25)
    assert [e for e in journal.events] == [("record", t) for t in range(25)]
    assert len(steps) == 25


def test_recorded_outcome_is_the_executed_one(env, novice):
    records = []

    class Sink:
        def record(self, step):
            records.append(step)

    loop, _ = make_loop(env, novice, sink=Sink())
    while not loop.done:
        loop.step()
    assert records[-1].hitl.done and records[-1].outcome is not None
    assert [r.hitl for r in records] == loop.history
    assert sum(r.hitl.true_reward for r in records) == sum(s.true_reward for s in loop.history)


def test_a_held_step_keeps_its_proposal_and_state(env, novice):
    decider = ScriptedHolds()
    loop, vehicle = make_loop(env, novice, decider=decider)
    first = loop.step()
    assert isinstance(first, Held) and first.reason == "test hold"
    proposal = loop.pending_proposal
    second = loop.step()
    assert isinstance(second, Stepped)
    assert second.step.proposal is proposal  # re-offered, not re-sampled
    assert vehicle.holds == 1
    # The same seed without holds proposes the same actions: holding drew nothing.
    plain, _ = make_loop(copy.deepcopy(env), novice)
    for _ in range(5):
        loop.step()
    plain_steps = plain.run(max_steps=3)
    assert [s.agent_action for s in loop.history[:3]] == [s.agent_action for s in plain_steps]


def test_swap_happens_between_steps_and_keeps_the_gru_state(env, novice):
    swaps = []

    class Watch(LoopObserver):
        def on_swap(self, t, checkpoint_id):
            swaps.append((t, checkpoint_id))

    loop, _ = make_loop(env, novice, observers=[Watch()])
    loop.step()
    h_before = loop._h.clone()
    other = copy.deepcopy(novice)
    with torch.no_grad():
        for p in other.policy_head.parameters():
            p.add_(0.5)
    loop.policy.offer(other, 2)
    assert loop.policy.checkpoint_id == 1  # nothing changes until the next step
    stepped = loop.step()
    assert isinstance(stepped, Stepped)
    assert stepped.step.proposal.checkpoint_id == 2
    assert swaps == [(1, 2)]
    # The new weights proposed from the carried state: same h in, the other net's logits.
    expected = other.act(stepped.step.obs, loop.history[0].executed_action, h_before, greedy=True)
    assert np.allclose(stepped.step.proposal.probs, expected.probs, atol=1e-6)


def test_weights_of_another_architecture_are_refused(novice):
    slot = PolicySlot(novice, 1)
    with pytest.raises(SwapRefusedError):
        slot.offer(RiverNet(RiverNetConfig(latent_dim=32)), 9)
    assert not slot.has_pending and slot.checkpoint_id == 1


def test_steps_out_of_order_are_refused(env, novice):
    vehicle = SimVehicle(env)
    loop = StepLoop(vehicle, GroundTruthSegmenter(), PolicySlot(novice), Unreviewed(), vehicle)
    with pytest.raises(LoopStateError):
        loop.step()
    vehicle.start(ic_seed=1)
    loop.start()
    loop.run()
    with pytest.raises(LoopStateError):
        loop.step()


class Ends(LoopObserver):
    def __init__(self) -> None:
        self.reasons: list[str | None] = []

    def on_end(self, reason: str | None) -> None:
        self.reasons.append(reason)


def test_a_stopped_loop_tells_its_observers_once_and_steps_no_more(env, novice):
    ends = Ends()
    loop, _ = make_loop(env, novice, observers=[ends])
    loop.step()
    loop.end("stopped by the pilot")
    loop.end("stopped again")
    assert ends.reasons == ["stopped by the pilot"]
    assert loop.ended and not loop.done and loop.final_obs is None
    with pytest.raises(LoopStateError):
        loop.step()


def test_an_episode_that_ends_is_told_its_end_reason_once(env, novice):
    ends = Ends()
    loop, vehicle = make_loop(env, novice, observers=[ends])
    loop.run()
    loop.end("too late: the episode ended by itself")
    assert ends.reasons == [str(vehicle.info["end_reason"])]
    final = loop.final_obs
    assert final is not None and np.array_equal(final, env.current_observation())
    assert loop.final_obs is final  # read once


def test_preview_matches_execution(env):
    vehicle = SimVehicle(env)
    vehicle.start(ic_seed=3)
    for action in [(1, 1, 0, 1), (1, 2, 0, 1), (0, 1, 1, 1), NOOP]:
        predicted = vehicle.preview(action)
        executed = vehicle.execute(action)
        assert predicted == executed


def test_a_frame_renders_the_pose_it_was_taken_at(env):
    vehicle = SimVehicle(env, display_size=(64, 48))
    vehicle.start(ic_seed=3)
    frame = vehicle.read()
    expected = env.render_rgb((64, 48))
    vehicle.execute((1, 2, 0, 1))
    assert np.array_equal(frame.rgb(), expected)


class Overrides:
    """Overrides every proposal with an action other than the proposed one."""

    def decide(self, request):
        other = (1, 1, 0, 1) if tuple(request.proposal.action) != (1, 1, 0, 1) else NOOP
        return Decision(origin=DecisionOrigin.HUMAN, human_action=other)


@pytest.mark.parametrize("override", [False, True])
def test_a_step_is_simulated_once_more_only_when_overridden(env, novice, override):
    # The loop previews each proposal before asking for the decision: an approval reuses
    # that preview (one simulation per step), an override simulates its own action.
    moves: list[tuple[int, ...]] = []
    real_advance = env.advance

    def advance(action):
        moves.append(tuple(action))
        return real_advance(action)

    env.advance = advance
    loop, vehicle = make_loop(env, novice, decider=Overrides() if override else None)
    loop.sink = Journal(vehicle)
    loop.run(max_steps=5)
    expected = []
    for step in loop.history:
        expected.append(tuple(step.agent_action))
        if override:
            expected.append(tuple(step.executed_action))
    assert moves == expected


class _FailingEnd(LoopObserver):
    def on_end(self, reason: str | None) -> None:
        raise RuntimeError("this observer could not flush")


def test_every_observer_hears_the_end_when_one_fails_and_the_failure_is_raised(env, novice):
    first, last = Ends(), Ends()
    loop, _ = make_loop(env, novice, observers=[first, _FailingEnd(), last])
    loop.step()
    with pytest.raises(RuntimeError, match="could not flush"):
        loop.end("stopped by the pilot")
    assert first.reasons == ["stopped by the pilot"]
    assert last.reasons == ["stopped by the pilot"]
    assert loop.ended
