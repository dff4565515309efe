"""``open_vehicle``: one call from a URL to the loop's vehicle and frame source.

- ``"mavlink-sim"`` (or ``"mavlink-sim:PORT"``): starts the MAVLink vehicle simulator in
  this process on loopback, connects to it through MAVSDK and renders its FPV at its pose;
  the simulator's step sizes and river corridor are used, as the policy was trained on them.
- ``"udpin://..."``, ``"udpout://..."``, ``"tcpout://..."``, ``"serial://..."``: a real
  autopilot; ``video`` names the camera stream (RTSP/UDP URL or device index) read by
  ``FreshestFrameReader``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

from core.runner.interfaces import FrameSource
from core.runner.types import Frame
from core.sim.kinematics import StepSizes
from core.vehicle.config import SimSettings, VehicleConfig
from core.vehicle.events import FailsafeEvent
from core.vehicle.failsafes import PoseFence, RiverCorridorFence
from core.vehicle.mavsdk_vehicle import MavsdkVehicle, VehicleLinkError
from core.vehicle.simulator import MavlinkVehicleSim
from core.vehicle.video import FreshestFrameReader

SIM_SCHEME = "mavlink-sim"
DEFAULT_SIM_PORT = 14540


class SimCamera:
    """The simulator's FPV as a ``FrameSource``: rendered at the simulated vehicle's pose,
    with the vehicle's telemetry as the MAVLink link reports it."""

    def __init__(self, sim: MavlinkVehicleSim, vehicle: MavsdkVehicle) -> None:
        self.sim = sim
        self.vehicle = vehicle
        self._t = 0

    def read(self) -> Frame:
        """The view now."""
        frame = self.sim.frame(self._t)
        self._t += 1
        frame.telemetry = self.vehicle.telemetry.get().as_dict()
        return frame


@dataclass
class VehicleLink:
    """A connected vehicle, its frames, its fence, and (simulated) the simulator itself."""

    vehicle: MavsdkVehicle
    frames: FrameSource
    fence: PoseFence | None = None
    sim: MavlinkVehicleSim | None = None
    _closers: list[Callable[[], None]] = field(default_factory=list)

    def __iter__(self) -> Iterator[MavsdkVehicle | FrameSource]:
        """Unpacks as ``vehicle, frames``."""
        return iter((self.vehicle, self.frames))

    def close(self) -> None:
        """Disconnect, stop the video and the simulator (in that order)."""
        for close in reversed(self._closers):
            close()
        self._closers.clear()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_vehicle(
    url: str,
    config: VehicleConfig | None = None,
    *,
    video: str | int | None = None,
    sim_settings: SimSettings | None = None,
    fence: PoseFence | None = None,
    on_event: Callable[[FailsafeEvent], None] | None = None,
) -> VehicleLink:
    """Connect the vehicle named by ``url`` and its frame source (see the module doc)."""
    if url == SIM_SCHEME or url.startswith(SIM_SCHEME + ":"):
        return _open_sim(url, config, sim_settings, on_event)
    if video is None:
        raise VehicleLinkError(
            f"a real vehicle ({url}) needs a video source (RTSP/UDP URL or device)"
        )
    vehicle = MavsdkVehicle.connect(url, config, fence=fence, on_event=on_event)
    try:
        frames = FreshestFrameReader(video, telemetry=lambda: vehicle.telemetry.get().as_dict())
    except Exception:
        vehicle.close()
        raise
    return VehicleLink(vehicle, frames, fence, None, [vehicle.close, frames.close])


def _open_sim(
    url: str,
    config: VehicleConfig | None,
    settings: SimSettings | None,
    on_event: Callable[[FailsafeEvent], None] | None,
) -> VehicleLink:
    port_text = url[len(SIM_SCHEME) + 1 :] if ":" in url else str(DEFAULT_SIM_PORT)
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise VehicleLinkError(f"bad simulator port in {url!r} (use mavlink-sim:PORT)")
    port = int(port_text)
    sim = MavlinkVehicleSim(f"udpout:127.0.0.1:{port}", settings).start()
    env = sim.env.config
    sizes = StepSizes(
        env.vertical_step_m, env.yaw_step_deg, env.longitudinal_step_m, env.lateral_step_m
    )
    config = replace(config or VehicleConfig(), step_sizes=sizes, switches=env.switches)
    fence = RiverCorridorFence(
        sim.env.river, altitude_band_m=env.altitude_band_m, width_scale=env.corridor_width_scale
    )
    try:
        vehicle = MavsdkVehicle.connect(
            f"udpin://127.0.0.1:{port}", config, fence=fence, on_event=on_event
        )
    except Exception:
        sim.stop()
        raise
    return VehicleLink(vehicle, SimCamera(sim, vehicle), fence, sim, [sim.stop, vehicle.close])
