"""What a running server holds: settings, store, live sorties, the map, the login limiter,
the hot-swap's checkpoint watcher and the sorties' online retrainers."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from server.bootstrap import Store
from server.checkpoint_files import ActiveCheckpointProbe
from server.connections import ConnectionRegistry
from server.login_limits import LoginLimiter
from server.map.scene import MapServer
from server.online import OnlineRetrainer
from server.query_settings import QueryDefaults
from server.settings import ServerSettings
from server.sorties.manager import SortieManager
from server.swap import ActiveCheckpointWatcher


@dataclass
class AppState:
    """Built by the lifespan; reached by routes through ``server.deps``."""

    settings: ServerSettings
    store: Store
    manager: SortieManager
    limiter: LoginLimiter
    event_loop: asyncio.AbstractEventLoop
    # Delivers each new active checkpoint to the live sorties (server.swap); a promote or
    # rollback route pokes it so that its own change goes out at once.
    checkpoint_watcher: ActiveCheckpointWatcher
    map_server: MapServer | None = None  # when the map is enabled
    connections: ConnectionRegistry = field(default_factory=ConnectionRegistry)
    # One per sortie with online mode on (POST /api/sorties/{id}/online), by sortie id.
    online_retrainers: dict[int, OnlineRetrainer] = field(default_factory=dict)
    # /api/ready's check of the active checkpoint's file; it remembers the last file it read.
    checkpoint_probe: ActiveCheckpointProbe = field(init=False)
    # The query settings a sortie created without its own asks with (the admin sets them).
    query_defaults: QueryDefaults = field(init=False)

    def __post_init__(self) -> None:
        self.checkpoint_probe = ActiveCheckpointProbe(self.store.data_dir)
        self.query_defaults = QueryDefaults(self.store.data_dir)
