"""The FastAPI app factory: ``create_app(settings)``; all work happens in the lifespan."""

from __future__ import annotations

import asyncio
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import version
from pathlib import Path

import cv2
from fastapi import APIRouter, FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount
from starlette.types import Scope
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from core.runner import LoopObserver
from core.sim import RiverEnv
from server.api import ws
from server.api.body_limit import BodyLimit
from server.api.errors import ApiRoute, MethodTable, http_error_handler, validation_error_response
from server.api.openapi_errors import declare_errors
from server.api.routes import (
    auth,
    checkpoints,
    console,
    frames,
    health,
    jobs,
    online,
    promotion,
    queries,
    relabels,
    segmenter,
    sorties,
    stats,
    users,
)
from server.bootstrap import ADMIN_USERNAME, open_store
from server.log_redaction import install_token_redaction
from server.login_limits import LoginLimiter, LoginLimits
from server.map import MapServer, map_observer_factory, site_map_observer_factory
from server.map import proxy as map_proxy
from server.owner_proxy import OwnerProxy
from server.ownership import ServerLease, new_server_id
from server.segmenter_settings import SegmenterSettings
from server.settings import ServerSettings
from server.sorties.manager import ObserverFactory, SortieManager
from server.sorties.vehicles import mavlink_settings
from server.state import AppState
from server.swap import start_hot_swap
from storage.errors import StorageError

log = logging.getLogger("spar.serve")

WEB_DIR = Path(__file__).resolve().parent.parent / "web"
SHUTDOWN_REASON = "server shutdown"
# This server lost its lease (server.ownership): another server may have ended its sorties.
LEASE_LOST_REASON = "this server lost its lease in the store"
API_PREFIX = "/api"
# The REST routers, in the order their routes match; then the drone's video (issue 12)
# and retraining (issue 11).
REST_ROUTERS = (
    *(health, auth, console, sorties, relabels, frames, checkpoints, users),
    segmenter,
    *(jobs, promotion, online, stats),
    queries,  # issue 19: active queries
)


def api_router() -> APIRouter:
    """Every REST route and the WebSocket, under ``/api``."""
    router = APIRouter(prefix=API_PREFIX)
    for module in REST_ROUTERS:
        router.include_router(module.router)
    router.include_router(ws.router)
    return router


def api_routes() -> list[ApiRoute]:
    """Every REST route with its full path, as ``api_router`` serves them."""
    return [
        ApiRoute(API_PREFIX + route.path, route)
        for module in REST_ROUTERS
        for route in module.router.routes
        if isinstance(route, APIRoute)
    ]


class ConsolePages(Mount):
    """The pages of ``web/`` at ``/``, except under ``/api``: there an unknown path is a
    JSON 404 and a method the path lacks a 405 naming the ones it has, where the static
    files would answer (for any path) that only GET and HEAD exist."""

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        path = str(scope.get("path", ""))
        if path == API_PREFIX or path.startswith(API_PREFIX + "/"):
            return Match.NONE, {}
        return super().matches(scope)


def create_app(
    settings: ServerSettings | None = None,
    *,
    observer_factory: ObserverFactory | None = None,
    announce: bool = True,
) -> FastAPI:
    """The console app. ``observer_factory`` adds loop observers to each sortie (the map)."""
    settings = settings or ServerSettings()
    install_token_redaction()  # a ?token= in a logged request line is never written out

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        server_id = new_server_id()
        store = await run_in_threadpool(open_store, settings, server_id)
        if store.first_admin_password is not None and announce:
            # Printed once to the terminal, never logged or written anywhere.
            print(
                f"\n  First start: created user '{ADMIN_USERNAME}' with password "
                f"{store.first_admin_password}\n"
                f"  (change it: spar users passwd {ADMIN_USERNAME})\n",
                file=sys.stderr,
                flush=True,
            )
        map_server = await run_in_threadpool(_start_map, settings) if settings.map_enabled else None
        # Sorties fly side by side, one thread each: OpenCV's own worker threads (to share
        # one small remap or encode) only add hand-offs and wake-ups under that load.
        cv2.setNumThreads(1)
        manager = SortieManager(
            engine=store.engine,
            sessions=store.sessions,
            frames=store.frames,
            event_loop=asyncio.get_running_loop(),
            max_live=settings.max_live_sorties,
            frame_width=settings.stored_frame_width,
            observer_factory=_combined(
                observer_factory, map_observer_factory(map_server) if map_server else None
            ),
            vehicle=mavlink_settings(settings),
            segmenter_settings=SegmenterSettings(
                settings.data_dir, dict(settings.segmenter_params)
            ),
            site_observer_factory=site_map_observer_factory(map_server) if map_server else None,
            server_id=server_id,
        )
        lease = ServerLease(
            store.sessions,
            server_id,
            url=settings.internal_url,
            lease_s=settings.server_lease_s,
            on_lost=lambda: manager.stop_live(LEASE_LOST_REASON),
        )
        await run_in_threadpool(lease.start)
        state = AppState(
            settings=settings,
            store=store,
            manager=manager,
            limiter=LoginLimiter(
                LoginLimits(
                    per_pair=settings.login_max_failures,
                    per_name=settings.login_name_max_failures,
                    per_address=settings.login_address_max_failures,
                    window_s=settings.login_window_s,
                )
            ),
            event_loop=asyncio.get_running_loop(),
            # Promotions (REST, rollback, a worker's online mode) hot-swap into live sorties.
            checkpoint_watcher=start_hot_swap(store.sessions, manager),
            map_server=map_server,
        )
        app.state.spar = state
        token_recheck = asyncio.create_task(ws.recheck_open_tokens(state))
        try:
            yield
        finally:
            token_recheck.cancel()
            state.checkpoint_watcher.stop()
            await run_in_threadpool(manager.stop_all, SHUTDOWN_REASON)
            await run_in_threadpool(lease.stop)  # after its sorties ended: nothing to reap
            if map_server is not None:
                await run_in_threadpool(map_server.stop)
            store.engine.dispose()

    app = FastAPI(
        title="SPAR console",
        version=version("spar-console"),
        description="Human-in-the-loop river following: fly, oversee, relabel, retrain.",
        lifespan=lifespan,
    )
    app.include_router(api_router())
    # The 3-D map through this origin (/map/), behind the console's login (issue 20).
    app.include_router(map_proxy.router)
    routes = api_routes()
    declare_errors(app, routes)
    # Inside the body limit (a middleware added later wraps the ones before): a request
    # relayed to another server was bounded here first.
    app.add_middleware(OwnerProxy)
    app.add_middleware(BodyLimit, max_body_bytes=settings.max_body_bytes)
    app.add_exception_handler(
        StarletteHTTPException,
        http_error_handler(MethodTable(routes), settings.max_body_bytes),
    )

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_request: Request, exc: RequestValidationError) -> Response:
        return validation_error_response(exc)

    @app.exception_handler(StorageError)
    async def storage_error(_request: Request, exc: StorageError) -> JSONResponse:
        # A refusal by the store that a route did not map itself: the request was wrong.
        return JSONResponse({"detail": str(exc)}, status_code=422)

    if settings.trusted_proxies:
        # Only a proxy named in SPAR_TRUSTED_PROXIES may say who the client is
        # (X-Forwarded-For); from anyone else the header is ignored.
        app.add_middleware(ProxyHeadersMiddleware, trusted_hosts=settings.trusted_proxies)
    if WEB_DIR.is_dir():
        app.router.routes.append(
            ConsolePages("/", app=StaticFiles(directory=WEB_DIR, html=True), name="web")
        )
    return app


def _start_map(settings: ServerSettings) -> MapServer:
    # viser's own port stays on loopback: browsers reach the map at /map/ through the
    # console, which checks the session (server.map.proxy).
    map_proxy.require_loopback(settings.map_host)
    map_server = MapServer(host=settings.map_host, port=settings.map_port)
    map_server.start()
    log.info(
        "3-D map at %s%s (viser on %s, loopback only)",
        settings.console_url,
        map_proxy.MAP_PATH,
        settings.map_url,
    )
    return map_server


def _combined(*factories: ObserverFactory | None) -> ObserverFactory | None:
    """One observer factory calling each of ``factories`` in turn."""
    present = [f for f in factories if f is not None]
    if not present:
        return None

    def observers(sortie_id: int, env: RiverEnv) -> list[LoopObserver]:
        return [o for factory in present for o in factory(sortie_id, env)]

    return observers
