"""The viser 3-D map: every live sortie's river, drone, FPV frustum and trajectory.

- ``MapServer(host, port)``: ``start()`` / ``stop()``, ``url``; ``add_sortie``,
  ``update_drone``, ``add_step``, ``end_sortie``, ``remove_sortie``, ``focus``
  (``scene.py``; the nodes of one sortie in ``sortie_scene.py``).
- ``MapObserver(map_server, sortie_id)``: a ``LoopObserver`` that feeds the map from a
  sortie's step loop; ``map_observer_factory(map_server)`` makes one per new sortie
  (``site_map_observer_factory``: one flown at an imported site) (``observer.py``).
- ``river_geometry(river)`` / ``site_geometry(site)`` / ``RiverGeometry.from_polylines``:
  what is drawn of a simulated river, a surveyed site or any other, as polylines and
  boxes in local metres (``geometry.py``).
"""

from server.map.frames import MapPose
from server.map.geometry import (
    BridgeGeometry,
    Corridor,
    GeometryError,
    RiverGeometry,
    WaterBody,
    river_geometry,
    site_geometry,
)
from server.map.observer import MapObserver, map_observer_factory, site_map_observer_factory
from server.map.scene import (
    DuplicateSortieError,
    MapError,
    MapNotRunningError,
    MapPortInUseError,
    MapServer,
    UnknownSortieError,
)
from server.map.sortie_scene import FpvCamera
from server.map.trajectory import AGENT_RGB, END_RGB, OVERRIDE_RGB

__all__ = [
    "AGENT_RGB",
    "END_RGB",
    "OVERRIDE_RGB",
    "BridgeGeometry",
    "Corridor",
    "DuplicateSortieError",
    "FpvCamera",
    "GeometryError",
    "MapError",
    "MapNotRunningError",
    "MapObserver",
    "MapPortInUseError",
    "MapPose",
    "MapServer",
    "RiverGeometry",
    "UnknownSortieError",
    "WaterBody",
    "map_observer_factory",
    "river_geometry",
    "site_geometry",
    "site_map_observer_factory",
]
