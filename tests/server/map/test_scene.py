"""The map server: its page, the nodes of each sortie, colours, lifecycle, threads."""

from __future__ import annotations

import threading
import urllib.request

import numpy as np
import pytest
import viser.transforms as vtf
from viser import _messages as viser_messages

from core.sim.river import River
from core.vehicle.geo import GeoOrigin
from core.vehicle.sites import SiteGeometry
from server.map import (
    AGENT_RGB,
    END_RGB,
    OVERRIDE_RGB,
    DuplicateSortieError,
    MapNotRunningError,
    MapPortInUseError,
    MapServer,
    UnknownSortieError,
    site_geometry,
)
from server.map.trajectory import CHUNK_POINTS
from tests.server.map.scene_state import free_port, node, node_names, port_is_free, trajectory


def test_page_answers_on_loopback(map_server: MapServer) -> None:
    assert map_server.host == "127.0.0.1"
    assert map_server.url == f"http://127.0.0.1:{map_server.port}/"
    with urllib.request.urlopen(map_server.url, timeout=5) as resp:
        assert resp.status == 200
        assert b"<html" in resp.read(4096).lower()


def test_stop_frees_the_port_and_a_taken_port_is_refused() -> None:
    port = free_port()
    first = MapServer(port=port).start()
    try:
        with pytest.raises(MapPortInUseError, match=str(port)):
            MapServer(port=port).start()  # viser alone would silently take port + 1
    finally:
        first.stop()
    assert port_is_free(port)
    assert not first.running
    first.stop()  # idempotent
    with pytest.raises(MapNotRunningError):
        first.add_step(1, (0, 0, 5, 0), False, False)


def test_no_control_and_no_share_tunnel(map_server: MapServer, easy_river: River) -> None:
    map_server.add_sortie(1, easy_river)
    map_server.update_drone(1, (0.0, 0.0, 5.0, 0.0))
    server = map_server.viser_server
    # Viewing only: no GUI input, command or draggable gizmo a viewer could act with.
    assert not server.gui._gui_input_handle_from_uuid
    assert not server.gui._command_handle_from_uuid
    assert not server.scene._handle_from_transform_controls_name
    handlers = server._websock_server._incoming_handlers
    assert viser_messages.ShareUrlRequest not in handlers


def test_river_nodes_under_the_sortie_path(map_server: MapServer, medium_river: River) -> None:
    root = map_server.add_sortie(12, medium_river)
    assert root == "/sorties/12"
    names = node_names(map_server)
    expected = {
        "/sorties/12/river/ground",
        "/sorties/12/river/main/water",
        "/sorties/12/river/main/banks",
        "/sorties/12/river/main/centerline",
        "/sorties/12/river/tributaries/0/water",
        "/sorties/12/river/tributaries/0/banks",
        "/sorties/12/river/corridor/left_wall",
        "/sorties/12/river/corridor/right_edges",
        "/sorties/12/river/bridges/0/deck",
        "/sorties/12/river/bridges/1/pier_3",
        "/sorties/12/drone",
        "/sorties/12/drone/fpv",
        "/sorties/12/drone/label",
    }
    assert expected <= names
    deck = node(map_server, "/sorties/12/river/bridges/0/deck")
    sim_deck = medium_river.bridges[0].deck
    np.testing.assert_allclose(deck.position[:2], sim_deck.center, rtol=1e-6)
    assert deck.dimensions[2] == pytest.approx(sim_deck.z_top_m - sim_deck.z_bottom_m)
    # The corridor curtain spans the sim's altitude band (1..20 m by default).
    wall = node(map_server, "/sorties/12/river/corridor/left_wall")
    assert set(np.unique(wall.vertices[:, 2])) == {1.0, 20.0}
    assert not node(map_server, "/sorties/12/drone").visible  # no pose yet


def test_drone_and_frustum_follow_the_pose(map_server: MapServer, easy_river: River) -> None:
    map_server.add_sortie(1, easy_river)
    rgb = np.zeros((480, 640, 3), dtype=np.uint8)
    rgb[:240] = (200, 220, 255)
    map_server.update_drone(1, (10.0, -4.0, 6.0, np.radians(90)), rgb)
    drone = node(map_server, "/sorties/1/drone")
    assert drone.visible
    np.testing.assert_allclose(drone.position, (10.0, -4.0, 6.0))
    nose = vtf.SO3(np.asarray(drone.wxyz)).as_matrix() @ [1, 0, 0]
    np.testing.assert_allclose(nose, [0, 1, 0], atol=1e-9)  # yaw 90 deg: the nose points +y
    fpv = node(map_server, "/sorties/1/drone/fpv")
    assert fpv.image.shape == (120, 160, 3)  # downscaled before it is sent
    assert fpv.fov == pytest.approx(np.radians(73.7397953))
    with pytest.raises(ValueError, match="uint8"):
        map_server.update_drone(1, (0, 0, 5, 0), rgb.astype(np.float32))


def test_trajectory_colours_agent_override_end(map_server: MapServer, easy_river: River) -> None:
    map_server.add_sortie(3, easy_river)
    map_server.update_drone(3, (0.0, 0.0, 5.0, 0.0))
    flags = [(False, False), (True, False), (False, False), (True, False), (False, True)]
    for i, (intervened, done) in enumerate(flags):
        map_server.add_step(3, (float(i + 1), 0.0, 5.0, 0.0), intervened, done)
    dots = node(map_server, "/sorties/3/trajectory/0/dots")
    assert [tuple(c) for c in dots.colors] == [
        AGENT_RGB,
        OVERRIDE_RGB,
        AGENT_RGB,
        OVERRIDE_RGB,
        END_RGB,
    ]
    np.testing.assert_allclose(dots.points[:, 0], [1, 2, 3, 4, 5])
    end = node(map_server, "/sorties/3/trajectory/end")
    assert tuple(end.color) == END_RGB
    np.testing.assert_allclose(end.position, (5.0, 0.0, 5.0))
    lines = node(map_server, "/sorties/3/trajectory/0/lines")
    # The first line starts at the drone's start pose; each is coloured by its step.
    np.testing.assert_allclose(lines.points[0], [[0, 0, 5], [1, 0, 5]])
    assert tuple(lines.colors[1, 0]) == OVERRIDE_RGB


def test_end_sortie_marks_the_last_point(map_server: MapServer, easy_river: River) -> None:
    map_server.add_sortie("a", easy_river)
    map_server.add_step("a", (1.0, 0.0, 5.0, 0.0), False, False)
    map_server.add_step("a", (2.0, 0.0, 5.0, 0.0), True, False)
    map_server.end_sortie("a")
    map_server.end_sortie("a")  # idempotent
    dots = node(map_server, "/sorties/a/trajectory/0/dots")
    assert [tuple(c) for c in dots.colors] == [AGENT_RGB, END_RGB]
    np.testing.assert_allclose(node(map_server, "/sorties/a/trajectory/end").position, (2, 0, 5))
    assert "ended" in node(map_server, "/sorties/a/drone/label").text


def test_long_sorties_are_chunked(map_server: MapServer, easy_river: River) -> None:
    map_server.add_sortie(5, easy_river)
    n = CHUNK_POINTS + 10
    for i in range(n):
        map_server.add_step(5, (float(i), 0.0, 5.0, 0.0), i == CHUNK_POINTS, i == n - 1)
    first = node(map_server, "/sorties/5/trajectory/0/dots")
    second = node(map_server, "/sorties/5/trajectory/1/dots")
    assert len(first.points) == CHUNK_POINTS and len(second.points) == 10
    assert tuple(second.colors[0]) == OVERRIDE_RGB and tuple(second.colors[-1]) == END_RGB
    # The second chunk's first line joins it to the first chunk's last point.
    lines = node(map_server, "/sorties/5/trajectory/1/lines")
    np.testing.assert_allclose(lines.points[0, :, 0], [CHUNK_POINTS - 1, CHUNK_POINTS])


def test_two_sorties_do_not_collide(
    map_server: MapServer, medium_river: River, easy_river: River
) -> None:
    map_server.add_sortie(1, medium_river)
    map_server.add_sortie(2, easy_river)
    map_server.add_step(1, (1.0, 0.0, 5.0, 0.0), True, False)
    map_server.add_step(2, (1.0, 0.0, 5.0, 0.0), False, False)
    assert tuple(node(map_server, "/sorties/1/trajectory/0/dots").colors[0]) == OVERRIDE_RGB
    assert tuple(node(map_server, "/sorties/2/trajectory/0/dots").colors[0]) == AGENT_RGB
    # Side by side: each river is centred on its own slot, 2 km apart.
    c1, _ = map_server.sortie_scene(1).bounds_center()
    c2, _ = map_server.sortie_scene(2).bounds_center()
    np.testing.assert_allclose(c2 - c1, [map_server.slot_spacing_m, 0.0, 0.0], atol=1e-6)
    with pytest.raises(DuplicateSortieError):
        map_server.add_sortie(1, easy_river)
    map_server.remove_sortie(1)
    names = node_names(map_server)
    assert not any(n.startswith("/sorties/1/") or n == "/sorties/1" for n in names)
    assert "/sorties/2/trajectory/0/dots" in names
    assert map_server.sortie_ids() == ["2"]
    with pytest.raises(UnknownSortieError):
        map_server.add_step(1, (0, 0, 5, 0), False, False)
    map_server.add_sortie(3, medium_river)  # takes the freed slot 0
    c3, _ = map_server.sortie_scene(3).bounds_center()
    np.testing.assert_allclose(c3[:2], [0.0, 0.0], atol=1e-6)


def test_bad_sortie_ids_are_refused(map_server: MapServer, easy_river: River) -> None:
    for bad in ("a/b", "", "x" * 65, True, "../1"):
        with pytest.raises(ValueError, match="sortie id"):
            map_server.add_sortie(bad, easy_river)


@pytest.mark.timeout(30)
def test_concurrent_updates_from_sortie_threads(map_server: MapServer, easy_river: River) -> None:
    sorties, steps = 4, 60
    for s in range(sorties):
        map_server.add_sortie(s, easy_river)
    rgb = np.full((120, 160, 3), 90, dtype=np.uint8)
    errors: list[BaseException] = []
    start = threading.Barrier(sorties + 1)

    def fly(s: int) -> None:
        try:
            start.wait(timeout=10)
            for i in range(steps):
                pose = (float(i), float(s), 5.0, 0.0)
                map_server.add_step(s, pose, i % 7 == 0, i == steps - 1)
                map_server.update_drone(s, pose, rgb if i % 2 else None)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=fly, args=(s,)) for s in range(sorties)]
    for t in threads:
        t.start()
    # The viewer side keeps reading while the sorties write.
    start.wait(timeout=10)
    for _ in range(20):
        map_server.focus(0)
        node_names(map_server)
    for t in threads:
        t.join(timeout=20)
    assert not errors
    for s in range(sorties):
        points, colors = trajectory(map_server, s)
        assert len(points) == len(colors) == steps
        np.testing.assert_allclose(points[:, 0], np.arange(steps))
        np.testing.assert_allclose(points[:, 1], s)
        assert colors.count(OVERRIDE_RGB) == len(range(0, steps - 1, 7))
        assert colors[-1] == END_RGB


def test_old_ended_sorties_leave_the_map(easy_river: River) -> None:
    with MapServer(port=free_port(), max_ended=2) as server:
        for k in range(4):
            server.add_sortie(k, easy_river)
        server.end_sortie(0)
        server.end_sortie(1)
        server.end_sortie(2)
        server.add_sortie(4, easy_river)  # three ended, two kept: sortie 0 goes
        assert server.sortie_ids() == ["1", "2", "3", "4"]
        assert not any(n.startswith("/sorties/0/") for n in node_names(server))
    with pytest.raises(ValueError, match="max_ended"):
        MapServer(max_ended=-1)
    with pytest.raises(ValueError, match="port"):
        MapServer(port=0)
    assert MapServer("0.0.0.0", 8080).url == "http://127.0.0.1:8080/"
    assert MapServer("::1", 8080).url == "http://[::1]:8080/"


def test_a_surveyed_site_is_drawn_by_the_same_code(map_server: MapServer) -> None:
    ring = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 200.0], [0.0, 200.0]])
    site = SiteGeometry("pond", GeoOrigin(47.37, 8.54, 400.0), "polygon", ring)
    map_server.add_sortie("field1", site_geometry(site))
    names = node_names(map_server)
    assert {
        "/sorties/field1/river/water_polygons/0/water",
        "/sorties/field1/river/water_polygons/0/banks",
        "/sorties/field1/river/corridor/0_wall",
    } <= names
    assert not any(n.startswith("/sorties/field1/river/main") for n in names)
    wall = node(map_server, "/sorties/field1/river/corridor/0_wall")
    assert set(np.unique(wall.vertices[:, 2])) == set(site.altitude_band_m)


def test_updates_replace_each_other_in_the_replay_buffer(
    map_server: MapServer, easy_river: River
) -> None:
    # viser replays its buffer to every new viewer: updates through handles must
    # coalesce there, or a long sortie would grow memory and replay time per step.
    map_server.add_sortie(1, easy_river)
    buffer = map_server.viser_server._websock_server._broadcast_buffer
    rgb = np.zeros((120, 160, 3), dtype=np.uint8)

    def fly(steps: range) -> int:
        for i in steps:
            map_server.add_step(1, (float(i), 0.0, 5.0, 0.0), i % 3 == 0, False)
            map_server.update_drone(1, (float(i), 0.0, 5.0, 0.0), rgb)
        return len(buffer.message_from_id)

    after_5 = fly(range(5))
    assert fly(range(5, CHUNK_POINTS)) == after_5  # same chunk: nothing new kept
