"""The publisher: the loop's and the gate's stages as the messages of API.md, and the open
step it keeps for a viewer that connects mid-step (its proposal, its frames)."""

from __future__ import annotations

import numpy as np

from core.actions import describe_action
from core.model import RiverNet
from core.runner import (
    CountdownStop,
    Decision,
    DecisionOrigin,
    Execution,
    GateMode,
    LoopStep,
    PolicySlot,
    Proposal,
    VehiclePose,
    hitl_step,
)
from core.runner.gate import OpenStep
from server.sorties.hub import FRAME_MASK_PNG, FRAME_RGB_JPEG
from server.sorties.media import encode_jpeg, encode_mask_png
from server.sorties.publisher import SortiePublisher
from tests.server.sorties.fakes import HeldExecutor, RecordingHub, camera_frame, water_mask

# Yaw right, back and lateral left: the default switches fly only the yaw (no backward
# motion, the first branch that moves wins).
PROPOSED = (1, 2, 2, 0)
FLIES = (1, 2, 1, 1)


def proposal(action: tuple[int, int, int, int] = PROPOSED) -> Proposal:
    probs = np.full((4, 3), 1 / 3)
    return Proposal(action, logp=-1.25, probs=probs, reward_estimate=0.5, checkpoint_id=7)


def publisher(
    mode: GateMode = GateMode.GATE, viewers: int = 1
) -> tuple[SortiePublisher, RecordingHub, HeldExecutor]:
    hub, media = RecordingHub(viewers), HeldExecutor()
    auto = mode == GateMode.AUTO
    pub = SortiePublisher(hub=hub, media=media, policy=PolicySlot(RiverNet()), mode=mode, auto=auto)
    return pub, hub, media


def open_step(t: int, *, countdown_s: float | None, stopped: bool = False) -> OpenStep:
    ends = None if countdown_s is None else 100.0 + countdown_s
    return OpenStep(t, GateMode.VETO, 100.0, ends, 102.5, countdown_stopped=stopped)


def test_a_proposal_shows_once_the_gate_opens_it_with_its_timers():
    pub, hub, _ = publisher(GateMode.VETO)
    pub.on_proposal(4, camera_frame(4), proposal())
    assert hub.of_type("proposal") == []  # nobody can decide it yet
    pub.step_opened(open_step(4, countdown_s=0.75))
    [message] = hub.of_type("proposal")
    assert message["t"] == 4 and message["action"] == list(PROPOSED)
    assert message["flies"] == list(FLIES) and message["describe"] == "yaw right"
    assert message["describe_proposed"] == describe_action(PROPOSED) != "yaw right"
    assert message["probs"] == np.round(np.full((4, 3), 1 / 3), 4).tolist()
    assert message["checkpoint_id"] == 7 and message["mode"] == "veto"
    assert message["countdown_ms"] == 750 and message["timeout_ms"] == 2500
    assert message["countdown_stopped"] is False
    assert pub.open_proposal(4) == message  # what a reconnecting viewer gets


def test_auto_mode_shows_a_proposal_at_once():
    pub, hub, _ = publisher(GateMode.AUTO)
    pub.on_proposal(0, camera_frame(0), proposal())
    [message] = hub.of_type("proposal")
    assert message["countdown_ms"] is None and message["timeout_ms"] is None


def test_an_opening_for_another_step_shows_nothing():
    pub, hub, _ = publisher()
    pub.on_proposal(2, camera_frame(2), proposal())
    pub.step_opened(open_step(3, countdown_s=None))
    assert hub.of_type("proposal") == []
    assert pub.open_proposal(3) is None
    kept = pub.open_proposal(2)
    assert kept is not None and kept["timeout_ms"] is None


def test_a_countdown_stop_is_told_with_the_waiting_steps_proposal_kept_stopped():
    pub, hub, _ = publisher(GateMode.VETO)
    pub.on_proposal(5, camera_frame(5), proposal())
    pub.step_opened(open_step(5, countdown_s=0.5))
    pub.countdown_stopped(CountdownStop(seen_t=4, step=open_step(5, countdown_s=None)))
    [told] = hub.of_type("countdown_stopped")
    assert told["t"] == 5 and told["seen_t"] == 4
    assert told["proposal"]["countdown_stopped"] is True
    assert told["proposal"]["countdown_ms"] is None and told["proposal"]["timeout_ms"] == 2500
    assert pub.open_proposal(5) == told["proposal"]


def test_a_countdown_stop_between_steps_names_no_proposal():
    pub, hub, _ = publisher(GateMode.VETO)
    pub.on_proposal(5, camera_frame(5), proposal())
    pub.countdown_stopped(CountdownStop(seen_t=5, step=None))
    assert hub.of_type("countdown_stopped") == [
        {"type": "countdown_stopped", "t": None, "seen_t": 5, "proposal": None}
    ]
    kept = pub.open_proposal(5)
    assert kept is not None and kept["countdown_stopped"] is False


def test_watched_frames_are_encoded_off_the_loop_published_and_kept():
    pub, hub, media = publisher(viewers=1)
    frame = camera_frame(3)
    pub.on_proposal(3, frame, proposal())
    assert hub.frames == []  # the loop's thread never encodes
    media.run_all()
    expected = [
        (FRAME_RGB_JPEG, 3, encode_jpeg(frame.rgb())),
        (FRAME_MASK_PNG, 3, encode_mask_png(water_mask())),
    ]
    assert hub.frames == expected
    assert pub.frames_of(3) == expected
    assert pub.frames_of(4) == []  # only the open step's


def test_unwatched_frames_are_encoded_for_the_first_newcomer_only():
    pub, _, media = publisher(viewers=0)
    frame = camera_frame(0)
    frame.segmentation = np.ones((128, 128), dtype=np.float32)  # the loop's mask wins
    pub.on_proposal(0, frame, proposal())
    assert media.jobs == []
    first = pub.frames_of(0)
    assert [kind for kind, _, _ in first] == [FRAME_RGB_JPEG, FRAME_MASK_PNG]
    assert first[1][2] == encode_mask_png(frame.segmentation)
    again = pub.frames_of(0)
    assert all(a[2] is b[2] for a, b in zip(first, again, strict=True))  # not encoded twice


def test_a_late_encoding_never_shadows_the_newer_steps_frames():
    pub, hub, media = publisher(viewers=1)
    pub.on_proposal(0, camera_frame(0, water_from_col=10), proposal())
    newer = camera_frame(1, water_from_col=90)
    pub.on_proposal(1, newer, proposal())
    media.run_all()  # step 0's encoding finishes after step 1 was proposed
    assert [t for _, t, _ in hub.frames] == [0, 0, 1, 1]
    assert pub.frames_of(1) == [
        (FRAME_RGB_JPEG, 1, encode_jpeg(newer.rgb())),
        (FRAME_MASK_PNG, 1, encode_mask_png(water_mask(90))),
    ]


def test_a_step_is_told_with_the_running_totals():
    pub, hub, _ = publisher()
    frame = camera_frame(0)
    overridden = Decision(origin=DecisionOrigin.HUMAN, human_action=(1, 1, 1, 0))
    pose = VehiclePose(1.0, 2.0, 8.0, 0.25)
    execution = Execution(0.75, terminated=False, truncated=False, end_reason=None, pose=pose)
    obs = np.zeros(256, dtype=np.uint8)
    step = LoopStep(
        t=0,
        frame=frame,
        mask=water_mask(),
        obs=obs,
        proposal=proposal(),
        decision=overridden,
        executed=(1, 1, 1, 0),
        outcome=execution,
        hitl=hitl_step(obs, proposal(), overridden, execution),
    )
    pub.on_step(step, execution)
    [message] = hub.of_type("step")
    assert message["agent_action"] == list(PROPOSED) and message["executed"] == [1, 1, 1, 0]
    assert message["intervened"] is True and message["decision_source"] == "human"
    assert message["pose"] == {"x": 1.0, "y": 2.0, "z": 8.0, "yaw": 0.25}
    assert message["stats"] == {
        "steps": 1,
        "interventions": 1,
        "intervention_rate_50": 1.0,
        "episode_reward": 0.75,
    }
    assert pub.stats.steps == 1


def test_holds_and_swaps_are_told():
    pub, hub, _ = publisher()
    pub.held(6, "no overseer")
    pub.on_swap(7, 12)
    assert hub.messages == [
        {"type": "hold", "t": 6, "reason": "no overseer"},
        {"type": "checkpoint", "checkpoint_id": 12, "t": 7},
    ]
