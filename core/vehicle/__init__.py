"""Vehicle links: a MAVLink drone through MAVSDK, its video, failsafes, and a simulator.

- ``open_vehicle(url, config)`` -> ``VehicleLink`` (unpacks as ``vehicle, frames``): the
  loop's ``Vehicle`` and ``FrameSource`` for ``mavlink-sim`` or a real autopilot URL.
- ``MavsdkVehicle``: body-frame waypoint increments as offboard setpoints, pre-flight
  checks, hold / land / RTL, telemetry.
- ``FailsafeGuard``: link loss, GPS, low battery, failed commands and the geofence around
  any decider; each trip a ``FailsafeEvent`` for the store.
- ``MavlinkVehicleSim``: a PX4-speaking autopilot over the simulator's river, with faults.
"""

from core.vehicle.config import FIELD_STEP_SIZES, SimSettings, VehicleConfig, VehicleConfigError
from core.vehicle.events import FailsafeEvent, FailsafeKind, FailsafeResponse
from core.vehicle.failsafes import FailsafeConfig, FailsafeGuard, PolygonFence, RiverCorridorFence
from core.vehicle.link import SimCamera, VehicleLink, open_vehicle
from core.vehicle.mavsdk_vehicle import (
    CommandFailedError,
    MavsdkVehicle,
    PreflightError,
    VehicleLinkError,
)
from core.vehicle.simulator import MavlinkVehicleSim
from core.vehicle.video import FreshestFrameReader, VideoSourceError

__all__ = [
    "FIELD_STEP_SIZES",
    "CommandFailedError",
    "FailsafeConfig",
    "FailsafeEvent",
    "FailsafeGuard",
    "FailsafeKind",
    "FailsafeResponse",
    "FreshestFrameReader",
    "MavlinkVehicleSim",
    "MavsdkVehicle",
    "PolygonFence",
    "PreflightError",
    "RiverCorridorFence",
    "SimCamera",
    "SimSettings",
    "VehicleConfig",
    "VehicleConfigError",
    "VehicleLink",
    "VehicleLinkError",
    "VideoSourceError",
    "open_vehicle",
]
