"""The 3-D map through the console's origin (server.map.proxy): refused without a
session or with a role that does not watch sorties, shown with one; viser's scene
reaches a viewer through the relay and the viewer's messages reach viser; bad input
(unknown paths, other methods, oversized or text frames) gets a clear refusal; a logout
or an expired token cuts the map's socket."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
import typer
import viser
from pydantic import SecretStr
from sqlalchemy import update
from typer.testing import CliRunner
from websockets.exceptions import ConnectionClosed

from core.sim import make_river
from server.app import create_app
from server.embedded import LiveServer, live_server
from server.map.proxy import MAP_PATH, require_loopback
from server.map.scene import MapError
from server.security import SESSION_COOKIE
from server.settings import ServerSettings
from storage.models import ApiToken
from storage.models.base import utcnow
from storage.users import hash_token
from tests.polling import wait_for
from tests.server.conftest import ADMIN_PASSWORD, PASSWORDS, Tokens
from tests.server.map.scene_state import free_port
from tests.server.map.viewer import MapViewer, created_nodes, replay_done

pytestmark = pytest.mark.timeout(120)

VISER_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The console with its map (the package's ``server`` runs without one)."""
    with live_server(
        tmp_path_factory.mktemp("console"),
        admin_password=ADMIN_PASSWORD,
        map_enabled=True,
        map_port=free_port(),
        token_recheck_s=0.2,
    ) as live:
        yield live


def _cookie(token: str) -> dict[str, str]:
    return {"Cookie": f"{SESSION_COOKIE}={token}"}


def _viewer(server: LiveServer, token: str | None, **headers: str) -> MapViewer:
    sent = (_cookie(token) if token else {}) | {"Origin": server.url} | headers
    return MapViewer(f"{server.ws_url}/map", sent)


def _closed_with(viewer: MapViewer, limit_s: float = 10.0) -> tuple[int, str]:
    """The close code and reason the console ends ``viewer``'s socket with."""
    with pytest.raises(ConnectionClosed) as closed:
        viewer.until(lambda _: False, limit_s)
    assert closed.value.rcvd is not None, "closed without a close frame"
    return closed.value.rcvd.code, closed.value.rcvd.reason


def test_the_map_page_is_refused_without_a_session_and_to_other_roles(server, tokens: Tokens):
    with httpx.Client(base_url=server.url) as http:
        anonymous = http.get(MAP_PATH)
        assert anonymous.status_code == 401, anonymous.text
        assert "not logged in" in anonymous.json()["detail"]
        forged = http.get(MAP_PATH, headers=_cookie("spar_not-a-token"))
        assert forged.status_code == 401
        annotator = http.get(MAP_PATH, headers=_cookie(tokens.annotator))
        assert annotator.status_code == 403
        assert "overseer" in annotator.json()["detail"]
    assert "<html" not in anonymous.text  # nothing of viser's page leaked


def test_the_map_page_is_viser_s_through_the_console_with_a_session(server, tokens: Tokens):
    with httpx.Client(base_url=server.url) as http:
        for headers in (_cookie(tokens.overseer), {"Authorization": f"Bearer {tokens.admin}"}):
            page = http.get(MAP_PATH, headers=headers)
            assert page.status_code == 200, page.text
            assert page.content == VISER_PAGE.read_bytes()  # gzip passed through, decoded here
            assert page.headers["content-type"].startswith("text/html")
            assert page.headers["cache-control"] == "no-store"
            policy = page.headers["content-security-policy"]
            assert policy == "frame-ancestors 'self'; connect-src 'self' data: blob:"
        head = http.head(MAP_PATH, headers=_cookie(tokens.overseer))
        assert head.status_code == 200 and head.content == b""
        # /api/console points the overseer page's iframe here, never at viser's port.
        console = http.get("/api/console", headers=_cookie(tokens.overseer)).json()
        assert console["map_url"] == MAP_PATH
        bare = http.get("/map", headers=_cookie(tokens.overseer))
        assert bare.status_code == 307 and bare.headers["location"] == MAP_PATH


@pytest.mark.parametrize(
    "path", ["nope.js", ".env", "%2e%2e/api/health", "a/%2e%2e/b", "x" * 300, "a//b", "a b"]
)
def test_an_unknown_map_path_is_a_clear_404(server, tokens: Tokens, path: str):
    with httpx.Client(base_url=server.url) as http:
        res = http.get(MAP_PATH + path, headers=_cookie(tokens.overseer))
    assert res.status_code == 404, (path, res.status_code)
    assert res.json()["detail"].startswith("no map file at /map/")


def test_a_link_to_another_scene_is_refused(server, tokens: Tokens):
    own = f"{server.ws_url}/map"
    with httpx.Client(base_url=server.url, headers=_cookie(tokens.overseer)) as http:
        # viser's page writes its own server into its URL: a reload sends it back.
        assert http.get(MAP_PATH, params={"websocket": own}).status_code == 200
        for params in (
            {"websocket": "ws://evil.example:8080"},
            {"websocket": f"ws://127.0.0.1:{server.state.map_server.port}"},  # viser's own
            {"playbackPath": "https://evil.example/scene.viser"},
        ):
            res = http.get(MAP_PATH, params=params)
            assert res.status_code == 400, params
            assert "this console's scene only" in res.json()["detail"]


def test_the_map_is_read_only(server, tokens: Tokens):
    with httpx.Client(base_url=server.url) as http:
        res = http.post(MAP_PATH, headers=_cookie(tokens.overseer), content=b"x")
    assert res.status_code == 405
    assert res.headers["allow"] == "GET, HEAD"
    assert "read-only" in res.json()["detail"]


def test_the_map_socket_is_refused_without_a_session_or_from_another_origin(server, tokens: Tokens):
    clients = server.state.map_server.viser_server.get_clients
    before = len(clients())
    cases = [
        (None, {}, 4401),
        ("spar_not-a-token", {}, 4401),
        (tokens.annotator, {}, 4403),
        (tokens.overseer, {"Origin": "http://evil.example"}, 4403),
    ]
    for token, headers, code in cases:
        viewer = _viewer(server, token, **headers)
        try:
            assert _closed_with(viewer)[0] == code, (token, headers)
        finally:
            viewer.close()
    assert len(clients()) == before  # none of them ever reached viser


def test_the_scene_reaches_a_viewer_through_the_console_and_its_camera_reaches_viser(
    server, tokens: Tokens
):
    map_server = server.state.map_server
    viewer = _viewer(server, tokens.overseer)
    try:
        assert viewer.socket.subprotocol == f"viser-v{viser.__version__}"
        viewer.until(replay_done)  # the scene's replay, decoded: no frame was altered
        map_server.add_sortie(41, make_river("easy", 3))
        map_server.update_drone(41, (0.0, 0.0, 5.0, 0.0))
        wanted = {"/sorties/41/river/main/water", "/sorties/41/drone/fpv"}
        viewer.until(lambda new: wanted <= created_nodes(new))
        # The other way: viser's client reports its camera; viser must decode it.
        camera = {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [12.5, -3.25, 40.0],
            "fov": 1.0,
            "near": 0.01,
            "far": 1000.0,
            "image_height": 480,
            "image_width": 640,
            "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0],
        }
        viewer.send(camera)

        def camera_arrived() -> bool:
            return any(
                tuple(c.camera.position) == (12.5, -3.25, 40.0)
                for c in map_server.viser_server.get_clients().values()
            )

        wait_for(camera_arrived, what="the viewer's camera at viser")
    finally:
        viewer.close()
        map_server.remove_sortie(41)


def test_an_oversized_or_text_frame_closes_the_map_socket_with_its_reason(server, tokens: Tokens):
    viewer = _viewer(server, tokens.overseer)
    try:
        viewer.until(replay_done)
        viewer.socket.send(b"\0" * (256 * 1024 + 1))
        code, reason = _closed_with(viewer)
        assert (code, reason) == (1009, "map viewer message over 262144 bytes")
    finally:
        viewer.close()
    viewer = _viewer(server, tokens.overseer)
    try:
        viewer.until(replay_done)
        viewer.socket.send("hello")
        assert _closed_with(viewer) == (1003, "the map takes binary viser messages only")
    finally:
        viewer.close()


def _fresh_token(server: LiveServer, name: str = "olga") -> str:
    return server.login(name, PASSWORDS[name])


def test_a_logout_cuts_the_map_socket_at_once(server, tokens: Tokens):
    token = _fresh_token(server)
    viewer = _viewer(server, token)
    try:
        viewer.until(replay_done)
        with server.client(token) as http:
            assert http.post("/api/auth/logout").status_code == 204
        code, reason = _closed_with(viewer, limit_s=5.0)
        assert (code, reason) == (4401, "logged out")
    finally:
        viewer.close()
    with httpx.Client(base_url=server.url) as http:
        assert http.get(MAP_PATH, headers=_cookie(token)).status_code == 401


def test_an_expired_session_cuts_the_map_socket(server, tokens: Tokens):
    token = _fresh_token(server)
    viewer = _viewer(server, token)
    try:
        viewer.until(replay_done)
        with server.state.store.sessions() as session:
            session.execute(
                update(ApiToken)
                .where(ApiToken.token_sha256 == hash_token(token))
                .values(expires_at=utcnow() - timedelta(seconds=1))
            )
            session.commit()
        code, reason = _closed_with(viewer, limit_s=5.0)
        assert code == 4401 and "expired" in reason
    finally:
        viewer.close()


def test_viser_binds_loopback_only():
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        require_loopback(host)
    for host in ("0.0.0.0", "::", "", "10.0.0.5", "example.org"):
        with pytest.raises(MapError, match="loopback only"):
            require_loopback(host)


def test_a_console_asked_to_publish_viser_does_not_start(tmp_path: Path):
    settings = ServerSettings(
        data_dir=tmp_path,
        map_host="0.0.0.0",
        map_port=free_port(),
        admin_password=SecretStr("a" * 12),
    )
    app = create_app(settings, announce=False)

    async def start() -> None:
        async with app.router.lifespan_context(app):
            pass

    with pytest.raises(MapError, match="loopback only"):
        asyncio.run(start())


def test_spar_serve_refuses_to_publish_viser(tmp_path: Path):
    from server.cli.serve_command import serve_command

    app = typer.Typer()
    app.command()(serve_command)
    env = {"SPAR_MAP_HOST": "0.0.0.0"}
    result = CliRunner().invoke(app, ["--data-dir", str(tmp_path)], env=env)
    assert result.exit_code == 2
    assert "loopback only" in result.output
