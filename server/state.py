"""What a running server holds: settings, store, live sorties, the map, the login limiter."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from server.bootstrap import Store
from server.checkpoint_files import ActiveCheckpointProbe
from server.connections import ConnectionRegistry
from server.login_limits import LoginLimiter
from server.settings import ServerSettings
from server.sorties.manager import SortieManager

if TYPE_CHECKING:
    from server.map import MapServer


@dataclass
class AppState:
    """Built by the lifespan; reached by routes through ``server.deps``."""

    settings: ServerSettings
    store: Store
    manager: SortieManager
    limiter: LoginLimiter
    event_loop: asyncio.AbstractEventLoop
    map_server: MapServer | None = None  # when the map is enabled
    connections: ConnectionRegistry = field(default_factory=ConnectionRegistry)
    # /api/ready's check of the active checkpoint's file; it remembers the last file it read.
    checkpoint_probe: ActiveCheckpointProbe = field(init=False)

    def __post_init__(self) -> None:
        self.checkpoint_probe = ActiveCheckpointProbe(self.store.data_dir)
