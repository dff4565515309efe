"""The server's settings: one pydantic ``BaseSettings`` read from the environment and ``.env``.

Every variable is ``SPAR_<NAME>`` (``SPAR_PORT``, ``SPAR_MAP_PORT``, ``SPAR_DATA_DIR``,
``SPAR_DATABASE_URL``, ``SPAR_ADMIN_PASSWORD``...). Built in the app factory, never at
import time, so tests point it at a temporary store.
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from storage.settings import StoreSettings, default_sqlite_url


class ServerSettings(BaseSettings):
    """What ``spar serve`` listens on, where it stores, and the console's safety timings."""

    model_config = SettingsConfigDict(env_prefix="SPAR_", env_file=".env", extra="ignore")

    host: str = "127.0.0.1"  # loopback unless configured otherwise
    port: Annotated[int, Field(ge=1, le=65535)] = 8000
    map_host: str = "127.0.0.1"
    map_port: Annotated[int, Field(ge=1, le=65535)] = 8080
    map_enabled: bool = True
    data_dir: Path = Path("data")
    database_url: str | None = None
    sqlite_synchronous: Literal["FULL", "NORMAL"] = "FULL"
    # First start only: the admin's password (else a random one is printed once).
    admin_password: SecretStr | None = None
    session_hours: Annotated[float, Field(gt=0, le=24 * 30)] = 12.0
    # Gate mode: how long a step waits for the overseer before the vehicle holds.
    decision_timeout_s: Annotated[float, Field(gt=0, le=600)] = 30.0
    veto_window_s: Annotated[float, Field(gt=0, le=30)] = 2.0
    # Failed logins (server.security.LoginLimiter), each counted over login_window_s: for
    # one name from one address; for one name from anywhere; from one address for any
    # name. The last two spare a name that has logged in from that address before.
    login_max_failures: Annotated[int, Field(ge=1)] = 5
    login_name_max_failures: Annotated[int, Field(ge=1)] = 20
    login_address_max_failures: Annotated[int, Field(ge=1)] = 50
    login_window_s: Annotated[float, Field(gt=0)] = 300.0
    # Proxies (addresses or networks, e.g. ["10.0.0.5", "172.18.0.0/16"]) whose
    # X-Forwarded-For names the client; from any other peer the header is ignored.
    trusted_proxies: list[str] = Field(default_factory=list)
    # The largest request body read (a bigger one is a 413, unparsed); the largest
    # legitimate ones fit in half of the default (tests/server/test_request_bodies.py).
    max_body_bytes: Annotated[int, Field(ge=1024, le=16 * 2**20)] = 64 * 1024
    # How often open WebSockets' tokens are re-read from the store: a revocation made
    # outside this process (``spar users revoke-token``) or an expiry closes them within
    # this; one made through the API closes them at once.
    token_recheck_s: Annotated[float, Field(gt=0, le=60)] = 0.5
    cookie_secure: bool = False  # set behind HTTPS
    # Origins besides the console's own allowed to open the WebSocket / send cookies.
    allowed_origins: list[str] = Field(default_factory=list)
    max_live_sorties: Annotated[int, Field(ge=1, le=256)] = 16
    # Several servers on one store (README, "More than one machine"): the base URL the
    # other servers reach this one at (default http://<host>:<port>, the host name when
    # bound to every interface), and the lease its heartbeat renews (server.ownership).
    server_url: str | None = None
    server_lease_s: Annotated[float, Field(ge=1, le=300)] = 10.0
    # Stored RGB frames are downscaled to this width (height keeps the 4:3 aspect).
    stored_frame_width: Annotated[int, Field(ge=64, le=640)] = 320
    # The vehicle sorties fly: the built-in simulator, a MAVLink autopilot at vehicle_url
    # (camera at video, corridor from an imported site), or the MAVLink vehicle simulator
    # started in this process (the whole MAVLink path without hardware).
    vehicle: Literal["sim", "mavlink", "mavlink-sim"] = "sim"
    vehicle_url: str | None = None  # e.g. udpin://0.0.0.0:14540, serial:///dev/ttyACM0:57600
    video: str | None = None  # e.g. rtsp://192.168.1.10:8554/fpv, or a device index
    site: str | None = None  # an imported site (spar sites import): scenario and geofence
    takeoff_altitude_m: Annotated[float, Field(gt=0, le=120)] = 8.0
    # Pre-flight: no take-off (and no step) with fewer satellites (the authors' drone: 9).
    min_satellites: Annotated[int, Field(ge=0, le=64)] = 9
    # The OpenCV water segmenter's parameters on real video (WaterSegmenterParams fields,
    # JSON in SPAR_SEGMENTER_PARAMS): the starting values; the admin page tunes them
    # (server.segmenter_settings) and each sortie stores the values it flew with.
    segmenter_params: dict[str, int | float] = Field(default_factory=dict)

    def store(self) -> StoreSettings:
        """The store's settings: the URL, else SQLite in the data directory."""
        url = self.database_url or default_sqlite_url(self.data_dir)
        return StoreSettings(
            data_dir=self.data_dir, database_url=url, sqlite_synchronous=self.sqlite_synchronous
        )

    @property
    def console_url(self) -> str:
        """Where a browser on this machine opens the console."""
        return f"http://{_browser_host(self.host)}:{self.port}"

    @property
    def internal_url(self) -> str:
        """Where the other servers on the same store reach this one."""
        if self.server_url:
            return self.server_url.rstrip("/")
        host = socket.gethostname() if self.host in ("0.0.0.0", "::", "") else self.host
        return f"http://{host}:{self.port}"

    @property
    def map_url(self) -> str:
        """Where the viser map answers."""
        return f"http://{_browser_host(self.map_host)}:{self.map_port}"


def _browser_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
