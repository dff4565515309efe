"""What the pages need to know about this console: the map's address, modes, keys."""

from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter

from core.actions import BRANCHES, CHOICE_NAMES
from core.runner import GateMode
from core.sim.presets import PRESETS
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, StateDep
from server.map.proxy import MAP_PATH

router = APIRouter(tags=["console"], route_class=StrictJSONRoute)

# The authors' HITL tool's keys (ARCHITECTURE.md): branch -> (key for index 0, key for 2).
KEYS = {
    "vertical": ("w", "s"),
    "yaw": ("a", "d"),
    "longitudinal": ("i", "k"),
    "lateral": ("j", "l"),
}


@router.get("/console")
def console(principal: AnyRole, state: StateDep) -> dict[str, object]:
    """Map URL, modes, presets, branch names and keys, version."""
    return {
        # Same origin, behind the same login (server.map.proxy); never viser's own port.
        "map_url": MAP_PATH if state.map_server is not None else None,
        "modes": [str(m) for m in GateMode],
        "presets": sorted(PRESETS),
        "branches": list(BRANCHES),
        "choices": [list(c) for c in CHOICE_NAMES],
        "keys": {b: list(k) for b, k in KEYS.items()} | {"approve": "space", "estop": "Escape"},
        "decision_timeout_s": state.settings.decision_timeout_s,
        "version": version("spar-console"),
        "user": {
            "id": principal.user_id,
            "username": principal.username,
            "role": str(principal.role),
        },
    }
