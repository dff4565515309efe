"""What a browser connected to the map receives, and a restart after it has gone."""

from __future__ import annotations

from core.sim.river import River
from server.map import MapServer
from tests.server.map.scene_state import free_port
from tests.server.map.viewer import MapViewer, created_nodes, replay_done

# viser's GUI elements a viewer could act with (viser._messages, 1.1).
INPUT_MESSAGES = {
    "GuiButtonMessage",
    "GuiButtonHoldMessage",
    "GuiButtonGroupMessage",
    "GuiUploadButtonMessage",
    "GuiSliderMessage",
    "GuiMultiSliderMessage",
    "GuiNumberMessage",
    "GuiRgbMessage",
    "GuiRgbaMessage",
    "GuiCheckboxMessage",
    "GuiTextMessage",
    "GuiDropdownMessage",
    "GuiFormMessage",
    "GuiModalMessage",
}


def test_a_viewer_receives_the_sortie_live(easy_river: River) -> None:
    server = MapServer(port=free_port()).start()
    viewer = MapViewer(server.url)
    try:
        viewer.until(replay_done)
        server.add_sortie(4, easy_river)
        server.update_drone(4, (0.0, 0.0, 5.0, 0.0))
        river = {
            "/sorties/4/river/main/water",
            "/sorties/4/river/corridor/left_wall",
            "/sorties/4/river/bridges/0/deck",
            "/sorties/4/drone/fpv",
        }
        viewer.until(lambda new: river <= created_nodes(new))
        server.add_step(4, (1.0, 0.0, 5.0, 0.0), True, False)
        server.add_step(4, (2.0, 0.0, 5.0, 0.0), False, False)

        def dots_updated(new: list[dict]) -> bool:
            # The second step reaches the dots through their handle: an update message.
            updates = [
                m["updates"]
                for m in new
                if m.get("name") == "/sorties/4/trajectory/0/dots"
                and m["type"] == "SceneNodeUpdateMessage"
            ]
            return any("colors" in u for u in updates) and any("points" in u for u in updates)

        later = viewer.until(dots_updated)
        assert not created_nodes(later) & river  # nothing of the river was sent again
        # Viewing only: the viewer was offered nothing to press, type or drag.
        types = {m["type"] for m in viewer.messages}
        assert "GuiMarkdownMessage" in types  # the legend: GUI messages do reach the viewer
        assert not types & INPUT_MESSAGES
        assert not any("TransformControls" in t for t in types)
    finally:
        viewer.close()
        server.stop()


def test_restart_on_the_same_port_after_a_viewer(easy_river: River) -> None:
    port = free_port()
    server = MapServer(port=port).start()
    viewer = MapViewer(server.url)
    viewer.until(replay_done)
    server.stop()  # the viewer's connection leaves the port in TIME_WAIT
    viewer.close()
    again = MapServer(port=port).start()
    try:
        assert again.running and again.port == port
        again.add_sortie(1, easy_river)
    finally:
        again.stop()
