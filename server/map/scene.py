"""``MapServer``: the viser 3-D map of every live sortie, for viewing only.

It runs viser's own HTTP/WebSocket server on a loopback port beside the console (same
process, its own thread). Nothing on it can move a vehicle: the map adds no GUI
controls, and viser's "share" tunnel (which would publish the map on the internet) is
hidden and refused. Every public method is thread-safe: the sortie threads of the
console call it at once, and one lock keeps their updates from interleaving.

Frames: each sortie is drawn in its own world frame (x east, y north, z up, metres,
yaw counter-clockwise from +x) under ``/sorties/{id}``, whose root node is translated to
the sortie's slot so that several rivers (all starting near their origin) sit side by
side instead of on top of each other.
"""

from __future__ import annotations

import re
import socket
import threading
from types import TracebackType

import numpy as np
import viser
from viser import _messages as viser_messages

from core.sim.corridor import CorridorLimits
from core.sim.river import River
from server.map.geometry import RiverGeometry, river_geometry
from server.map.sortie_scene import FpvCamera, PoseLike, SortieScene

FPV_SIZE = (160, 120)  # (width, height) of the image shown on the frustum
FPV_JPEG_QUALITY = 70
MAX_ENDED_SORTIES = 8  # older ended sorties leave the map, so a long-running server stays small
SLOT_SPACING_M = 2000.0  # sortie k is centred at (k * spacing, 0): wider than any preset
LEGEND_MARKDOWN = (
    "**Trajectory** (the paper's field figure): green = executed agent step, "
    "red = overseer override, orange = end. Yellow fence: the flight corridor "
    "(lateral limits, altitude band). Grey boxes: bridge decks and piers. "
    "World frame: x east, y north, z up, metres."
)
_SORTIE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class MapError(RuntimeError):
    """The map cannot do what was asked (not running, port taken, unknown sortie, ...)."""


class MapNotRunningError(MapError):
    """A scene call before ``start()`` or after ``stop()``."""


class MapPortInUseError(MapError):
    """The requested port is taken (viser would silently move to another one)."""


class UnknownSortieError(MapError, LookupError):
    """No sortie of that id is on the map."""


class DuplicateSortieError(MapError):
    """A sortie of that id is already on the map."""


def _sortie_key(sortie_id: int | str) -> str:
    key = str(sortie_id)
    if isinstance(sortie_id, bool) or not _SORTIE_ID.match(key):
        raise ValueError(
            f"sortie id must be an int or 1..64 of [A-Za-z0-9_-] (a scene path part), "
            f"got {sortie_id!r}"
        )
    return key


class MapServer:
    """The viser map on ``host:port`` (loopback by default); ``start()`` / ``stop()``.

    ``fpv_size`` (width, height) is what FPV frames are shrunk to before they are sent;
    beyond ``max_ended`` ended sorties, the oldest ended one leaves the map when a new
    sortie arrives (live sorties always stay).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        *,
        label: str = "green agent · red override · orange end",
        fpv_size: tuple[int, int] = FPV_SIZE,
        jpeg_quality: int = FPV_JPEG_QUALITY,
        slot_spacing_m: float = SLOT_SPACING_M,
        max_ended: int = MAX_ENDED_SORTIES,
    ) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise ValueError(f"map port must be an integer in 1..65535, got {port!r}")
        if min(fpv_size) < 8 or max(fpv_size) > 1024:
            raise ValueError(f"fpv_size must be within 8..1024 pixels, got {fpv_size}")
        if isinstance(max_ended, bool) or not isinstance(max_ended, int) or max_ended < 0:
            raise ValueError(f"max_ended must be an integer >= 0, got {max_ended!r}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be within 1..100, got {jpeg_quality}")
        self.host = host
        self.port = port
        self.label = label
        self.fpv_size = (int(fpv_size[0]), int(fpv_size[1]))
        self.jpeg_quality = int(jpeg_quality)
        self.slot_spacing_m = float(slot_spacing_m)
        self.max_ended = int(max_ended)
        self._lock = threading.RLock()
        self._server: viser.ViserServer | None = None
        self._sorties: dict[str, SortieScene] = {}
        self._slots: dict[str, int] = {}

    # ---------------------------------------------------------------- lifecycle
    @property
    def url(self) -> str:
        """The map page's address (what the console embeds in its iframe)."""
        # A wildcard bind is reached through the loopback address in a browser.
        host = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(self.host, self.host)
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/"

    @property
    def running(self) -> bool:
        """Whether the map serves pages now."""
        return self._server is not None

    @property
    def viser_server(self) -> viser.ViserServer:
        """The underlying viser server (for its scene state); ``MapNotRunningError`` if stopped."""
        return self._require_server()

    def start(self) -> MapServer:
        """Serve the map; ``MapPortInUseError`` if the port is taken. Returns ``self``."""
        with self._lock:
            if self._server is not None:
                return self
            _check_port_free(self.host, self.port)
            server = viser.ViserServer(
                host=self.host, port=self.port, label=self.label, verbose=False
            )
            if server.get_port() != self.port:
                # Someone took the port between the check and the bind; viser moved on.
                server.stop()
                raise MapPortInUseError(f"map port {self.port} on {self.host} is in use")
            _refuse_share_tunnel(server)
            server.gui.configure_theme(show_share_button=False, show_logo=False)
            # Never colour alone (CONSOLE.md): the panel says what the colours mean; it
            # starts minimised so the map fills the console's small frame.
            server.gui.add_markdown(LEGEND_MARKDOWN)
            server.gui.main_panel.minimize()
            server.scene.set_up_direction("+z")
            server.scene.world_axes.visible = False
            # No HDRI: viser fetches it from a CDN, and the console may run offline.
            server.scene.configure_environment_map(hdri=None)
            server.scene.configure_default_lights(enabled=True, cast_shadow=False)
            self._server = server
            return self

    def stop(self) -> None:
        """Stop serving and free the port (idempotent); every sortie is forgotten."""
        with self._lock:  # held while stopping: no update runs on a half-stopped server
            server, self._server = self._server, None
            self._sorties.clear()
            self._slots.clear()
            if server is not None:
                server.stop()

    def __enter__(self) -> MapServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # ---------------------------------------------------------------- sorties
    def add_sortie(
        self,
        sortie_id: int | str,
        river: River | RiverGeometry,
        *,
        limits: CorridorLimits | None = None,
        camera: FpvCamera | None = None,
    ) -> str:
        """Draw a sortie's river (banks, centre line, corridor, bridges, tributaries).

        ``river`` is a simulated ``River`` (its corridor from ``limits``, default the
        simulator's) or any ``RiverGeometry``; ``camera`` sizes the FPV frustum (default
        the simulator's camera). Returns the sortie's scene path ``/sorties/{id}``.
        """
        key = _sortie_key(sortie_id)
        geometry = river if isinstance(river, RiverGeometry) else river_geometry(river, limits)
        with self._lock:
            server = self._require_server()
            if key in self._sorties:
                raise DuplicateSortieError(f"sortie {key} is already on the map")
            self._evict_ended()
            slot = next(k for k in range(len(self._slots) + 1) if k not in self._slots.values())
            lo, hi = geometry.bounds_xy()
            centre = (lo + hi) / 2
            offset = (slot * self.slot_spacing_m - float(centre[0]), -float(centre[1]))
            with server.atomic():
                sortie = SortieScene(
                    server.scene,
                    key,
                    geometry,
                    offset,
                    camera or FpvCamera(),
                    self.fpv_size,
                    self.jpeg_quality,
                )
            self._sorties[key] = sortie
            self._slots[key] = slot
            self._aim_initial_camera(sortie)
            return sortie.root

    def update_drone(
        self, sortie_id: int | str, pose: PoseLike, fpv_rgb: np.ndarray | None = None
    ) -> None:
        """Move the drone (world-frame pose) and, if given, show ``fpv_rgb`` (H, W, 3 uint8)."""
        with self._lock:
            sortie = self._sortie(sortie_id)
            first = sortie.last_pose is None
            with self._require_server().atomic():
                sortie.update_drone(pose, fpv_rgb)
            if first:
                # New viewers open behind the newest sortie's start, the river ahead.
                self._aim_initial_camera(sortie)

    def add_step(self, sortie_id: int | str, pose: PoseLike, intervened: bool, done: bool) -> None:
        """Extend the trajectory to ``pose`` (where the step took the drone): green for an
        executed agent step, red for an override, orange when ``done`` (the end)."""
        with self._lock:
            sortie = self._sortie(sortie_id)
            with self._require_server().atomic():
                sortie.add_step(pose, intervened, done)

    def end_sortie(self, sortie_id: int | str) -> None:
        """Mark the sortie ended (its last point orange, the frustum greyed); idempotent."""
        with self._lock:
            sortie = self._sortie(sortie_id)
            with self._require_server().atomic():
                sortie.end()

    def remove_sortie(self, sortie_id: int | str) -> None:
        """Take the sortie and all its nodes off the map."""
        with self._lock:
            sortie = self._sortie(sortie_id)
            sortie.remove()
            del self._sorties[sortie.sortie_id]
            del self._slots[sortie.sortie_id]

    def focus(self, sortie_id: int | str) -> None:
        """Point every connected viewer's camera (and new viewers') at the sortie's drone,
        or at its river when no pose has arrived yet."""
        with self._lock:
            sortie = self._sortie(sortie_id)
            position, look_at = self._camera_for(sortie)
            server = self._require_server()
            server.initial_camera.position = position
            server.initial_camera.look_at = look_at
            for client in server.get_clients().values():
                with client.atomic():
                    client.camera.position = position
                    client.camera.look_at = look_at

    def sortie_ids(self) -> list[str]:
        """Ids of the sorties on the map, in the order they were added."""
        with self._lock:
            return list(self._sorties)

    def sortie_scene(self, sortie_id: int | str) -> SortieScene:
        """The handles of one sortie (read them; change them only through this class)."""
        with self._lock:
            return self._sortie(sortie_id)

    # ---------------------------------------------------------------- helpers
    def _require_server(self) -> viser.ViserServer:
        if self._server is None:
            raise MapNotRunningError("the map is not running: call start() first")
        return self._server

    def _sortie(self, sortie_id: int | str) -> SortieScene:
        self._require_server()
        key = _sortie_key(sortie_id)
        try:
            return self._sorties[key]
        except KeyError:
            raise UnknownSortieError(f"no sortie {key} on the map") from None

    def _evict_ended(self) -> None:
        ended = [key for key, s in self._sorties.items() if s.ended]  # oldest first
        for key in ended[: max(0, len(ended) - self.max_ended)]:
            self._sorties.pop(key).remove()
            del self._slots[key]

    def _camera_for(
        self, sortie: SortieScene
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        centre, extent = sortie.bounds_center()
        if sortie.last_pose is not None:
            p = sortie.last_pose
            ox, oy = sortie.offset_xy
            target = np.array([p.x_m + ox, p.y_m + oy, 0.0])
            back = np.array([np.cos(p.yaw_rad), np.sin(p.yaw_rad), 0.0])
            # Behind and above the drone, looking a little ahead of it: the frustum, the
            # FPV image and the river the drone is about to fly are all in view.
            target = target + 15.0 * back + np.array([0.0, 0.0, p.z_m / 2])
            eye = target - 45.0 * back + np.array([0.0, 0.0, 30.0])
        else:
            target = centre
            eye = centre + np.array([0.0, -0.55 * extent, 0.5 * extent])
        return _xyz(eye), _xyz(target)

    def _aim_initial_camera(self, sortie: SortieScene) -> None:
        position, look_at = self._camera_for(sortie)
        server = self._require_server()
        server.initial_camera.position = position
        server.initial_camera.look_at = look_at


def _check_port_free(host: str, port: int) -> None:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        # As asyncio's server does: a port left in TIME_WAIT by a previous run is free,
        # one with a listener is not.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise MapPortInUseError(f"map port {port} on {host} is in use ({exc})") from None


def _refuse_share_tunnel(server: viser.ViserServer) -> None:
    """Drop viser's handler that opens a public share tunnel on a client's request."""
    # Hiding the button is not enough: any page on the port could still send the message.
    server._websock_server.unregister_handler(viser_messages.ShareUrlRequest)


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])
