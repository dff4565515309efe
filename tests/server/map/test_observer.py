"""``MapObserver`` on a real step loop: the map shows what the loop flew."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from core.model.novice import load_novice
from core.overseer.scripted import ScriptedOverseer
from core.runner import (
    Decision,
    DecisionOrigin,
    Episode,
    Execution,
    Frame,
    ScriptedDecider,
    VehiclePose,
    fly_episode,
    sim_rig,
)
from core.sim import RiverConfig, RiverEnv
from core.vehicle.geo import GeoOrigin
from core.vehicle.sites import SiteGeometry, buffer_polyline
from server.map import (
    AGENT_RGB,
    END_RGB,
    OVERRIDE_RGB,
    MapObserver,
    MapServer,
    map_observer_factory,
    site_map_observer_factory,
)
from server.map.demo import add_demo_sortie
from tests.server.map.scene_state import node, trajectory

_AUTO = Decision(origin=DecisionOrigin.AUTO)


class _StepStub:
    """The part of a ``LoopStep`` the observer reads."""

    def __init__(self, decision: Decision) -> None:
        self.decision = decision


def _execution(pose: VehiclePose | None, done: bool) -> Execution:
    return Execution(reward=0.0, terminated=done, truncated=False, end_reason=None, pose=pose)


def _fly(
    map_server: MapServer, observer: MapObserver, max_steps: int | None
) -> tuple[Episode, RiverEnv]:
    env = RiverEnv(RiverConfig(preset="easy", river_seed=3))
    map_server.add_sortie(observer.sortie_id, env.river)
    # From IC 2 the scripted overseer overrides steps 20 and 39.
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=0), env), ic_seed=2)
    episode = fly_episode(rig, load_novice().net, observers=[observer], seed=0, max_steps=max_steps)
    return episode, env


@pytest.mark.timeout(60)
def test_the_map_draws_the_flown_steps(map_server: MapServer) -> None:
    ticks = itertools.count(step=0.125)  # a frame every 1/8 s (exact in binary)
    observer = MapObserver(map_server, 7, fpv_max_hz=4.0, clock=lambda: next(ticks))
    episode, env = _fly(map_server, observer, max_steps=45)
    history = episode.history
    assert observer.failures == 0
    points, colors = trajectory(map_server, 7)
    assert len(points) == len(history)
    want = [OVERRIDE_RGB if s.intervened else AGENT_RGB for s in history[:-1]]
    # Stopped after 45 steps: the loop told the observer the flight ended, and the map shows it.
    assert colors == [*want, END_RGB]
    assert colors.count(OVERRIDE_RGB) == 2  # the colours were really put to the test
    pose = env.pose  # where the last step left the drone
    drone = node(map_server, "/sorties/7/drone")
    np.testing.assert_allclose(drone.position, (pose.x, pose.y, pose.z), rtol=1e-6)
    np.testing.assert_allclose(points[-1], drone.position, rtol=1e-6)
    # on_start and one proposal per step: every other frame is let through at 4 Hz.
    assert observer.fpv_sent == (1 + len(history) + 1) // 2
    assert node(map_server, "/sorties/7/drone/fpv").image.shape == (120, 160, 3)


def test_the_last_step_ends_the_sortie(map_server: MapServer, easy_river) -> None:
    map_server.add_sortie(2, easy_river)
    observer = MapObserver(map_server, 2)
    for t, (intervened, done) in enumerate([(False, False), (True, False), (False, True)]):
        step = _StepStub(Decision(DecisionOrigin.HUMAN, (1, 1, 0, 1)) if intervened else _AUTO)
        pose = VehiclePose(float(t), 0.0, 5.0, 0.0)
        observer.on_step(step, _execution(pose, done))  # type: ignore[arg-type]
    dots = node(map_server, "/sorties/2/trajectory/0/dots")
    assert [tuple(c) for c in dots.colors] == [AGENT_RGB, OVERRIDE_RGB, END_RGB]
    assert "ended" in node(map_server, "/sorties/2/drone/label").text
    np.testing.assert_allclose(node(map_server, "/sorties/2/drone").position, (2.0, 0.0, 5.0))


def test_a_stopped_sortie_is_marked_ended(map_server: MapServer, easy_river) -> None:
    map_server.add_sortie(3, easy_river)
    observer = MapObserver(map_server, 3)
    observer.on_step(_StepStub(_AUTO), _execution(VehiclePose(0.0, 0.0, 5.0, 0.0), False))  # type: ignore[arg-type]
    assert "ended" not in node(map_server, "/sorties/3/drone/label").text
    observer.on_end("stopped by olga")
    assert "ended" in node(map_server, "/sorties/3/drone/label").text


def test_a_held_step_shows_its_own_view(map_server: MapServer, easy_river) -> None:
    map_server.add_sortie(1, easy_river)
    now = [0.0]
    observer = MapObserver(map_server, 1, fpv_max_hz=5.0, clock=lambda: now[0])
    grey = np.full((480, 640, 3), 40, dtype=np.uint8)
    white = np.full((480, 640, 3), 250, dtype=np.uint8)
    pose = VehiclePose(1.0, 2.0, 5.0, 0.0)
    observer.on_start(Frame(t=0, rgb=grey, pose=pose), None)
    now[0] = 0.05  # the next proposal comes too soon for the throttle
    observer.on_proposal(0, Frame(t=1, rgb=white, pose=pose), None)  # type: ignore[arg-type]
    fpv = node(map_server, "/sorties/1/drone/fpv")
    assert fpv.image.mean() == pytest.approx(40)
    now[0] = 0.5  # the overseer is still deciding: the loop holds
    observer.on_hold(1, "no overseer")
    assert fpv.image.mean() == pytest.approx(250)
    assert observer.fpv_sent == 2


def test_a_failing_map_never_stops_the_flight(easy_river) -> None:
    stopped = MapServer(port=55439)  # never started: every call fails
    observer = MapObserver(stopped, 1)
    frame = Frame(t=0, rgb=np.zeros((48, 64, 3), np.uint8), pose=VehiclePose(0, 0, 5, 0))
    observer.on_start(frame, None)
    observer.on_hold(0, "no overseer")

    observer.on_step(_StepStub(_AUTO), _execution(frame.pose, True))  # type: ignore[arg-type]
    assert observer.failures == 2
    with pytest.raises(ValueError, match="fpv_max_hz"):
        MapObserver(stopped, 1, fpv_max_hz=-1.0)


def test_the_factory_draws_each_new_sortie(map_server: MapServer) -> None:
    factory = map_observer_factory(map_server, fpv_max_hz=2.0)
    env = RiverEnv(RiverConfig(preset="easy", river_seed=3, corridor_width_scale=0.5))
    (observer,) = factory(21, env)
    assert isinstance(observer, MapObserver) and observer.fpv_max_hz == 2.0
    corridor = map_server.sortie_scene(21).geometry.corridor
    assert corridor is not None
    water = map_server.sortie_scene(21).geometry.main
    assert water is not None
    np.testing.assert_allclose(
        np.linalg.norm(corridor.fences[0] - corridor.fences[1], axis=1),
        0.5 * np.linalg.norm(water.left_bank - water.right_bank, axis=1),
    )
    map_server.add_step(21, (1.0, 0.0, 5.0, 0.0), True, False)
    factory(21, env)  # the same id again (a store restarted from scratch): drawn anew
    assert map_server.sortie_scene(21).trajectory.n_points == 0


def test_a_sortie_at_an_imported_site_draws_the_site_as_its_river(map_server: MapServer) -> None:
    line = np.array([[0.0, -10.0], [0.0, 200.0], [150.0, 400.0]])
    site = SiteGeometry(
        "reach",
        GeoOrigin(47.37, 8.54, 400.0),
        "centreline",
        buffer_polyline(line, 10.0),
        line,
        20.0,
    )
    (observer,) = site_map_observer_factory(map_server)(31, site)
    geometry = map_server.sortie_scene(31).geometry
    assert geometry.label == "reach" and geometry.main is not None
    np.testing.assert_allclose(geometry.main.centerline, line)  # the surveyed centre line
    assert geometry.corridor is not None
    np.testing.assert_allclose(geometry.corridor.fences[0][:-1], site.corridor_m)  # the fence
    # The loop's poses land on it: the drone and its trajectory.
    observer.on_step(_StepStub(_AUTO), _execution(VehiclePose(0.0, 50.0, 8.0, 1.57), False))  # type: ignore[arg-type]
    points, colors = trajectory(map_server, 31)
    np.testing.assert_allclose(points, [[0.0, 50.0, 8.0]])
    assert colors == [AGENT_RGB]


def test_the_demo_flies_onto_the_map(map_server: MapServer) -> None:
    episode, observer = add_demo_sortie(
        map_server, "demo", preset="easy", river_seed=3, max_steps=6
    )
    points, colors = trajectory(map_server, "demo")
    assert len(points) == len(episode.history) == 6 and observer.failures == 0
    flown = [OVERRIDE_RGB if s.intervened else AGENT_RGB for s in episode.history[:-1]]
    assert colors == [*flown, END_RGB]  # the demo's flight is over: the map says so
