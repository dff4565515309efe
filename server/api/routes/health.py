"""Liveness and readiness (no credentials: for load balancers and `docker compose`).

Ready means a sortie can be created as the console creates it: the store answers and the
active checkpoint loads and its stored bytes hash to the registry's sha256 (checked again
when the row or its size changes, or after a minute: ``server.checkpoint_files``).
"""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from server.api.strict_json import StrictJSONRoute
from server.deps import StateDep
from server.state import AppState
from storage.checkpoints import active_checkpoint
from storage.db import ping

router = APIRouter(tags=["health"], route_class=StrictJSONRoute)


@router.get("/health")
def health() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get(
    "/ready",
    responses={
        503: {
            "description": "Not ready: the store does not answer or the active checkpoint"
            " does not load"
        }
    },
)
def ready(state: StateDep, response: Response) -> dict[str, object]:
    """The store answers, the active checkpoint loads, and the map runs (if enabled)."""
    try:
        ping(state.store.engine)
        database = "ok"
    except Exception as exc:  # readiness reports, it never raises
        database = f"error: {type(exc).__name__}"
    checkpoint = _active_checkpoint_state(state) if database == "ok" else "unknown"
    map_state = "disabled"
    if state.map_server is not None:
        map_state = "ok"
    ok = database == "ok" and checkpoint == "ok"
    if not ok:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return {
        "database": database,
        "checkpoint": checkpoint,
        "map": map_state,
        "ready": ok,
        "live_sorties": len(state.manager.live_runs()),
    }


def _active_checkpoint_state(state: AppState) -> str:
    """'ok', or 'error: <why>' when no checkpoint is active or its file does not load."""
    try:
        with state.store.sessions() as session:
            row = active_checkpoint(session)
            if row is None:
                return "error: no active checkpoint"
            problem = state.checkpoint_probe.problem(session, row)
    except Exception as exc:  # readiness reports, it never raises
        return f"error: {type(exc).__name__}"
    return "ok" if problem is None else f"error: {problem}"
