"""Liveness and readiness (no credentials: for load balancers and `docker compose`)."""

from __future__ import annotations

from fastapi import APIRouter, Response, status
from sqlalchemy import text

from server.api.strict_json import StrictJSONRoute
from server.deps import StateDep

router = APIRouter(tags=["health"], route_class=StrictJSONRoute)


@router.get("/health")
def health() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/ready", responses={503: {"description": "Not ready: the store does not answer"}})
def ready(state: StateDep, response: Response) -> dict[str, object]:
    """The store answers and the map runs (if enabled)."""
    try:
        with state.store.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        database = "ok"
    except Exception as exc:  # readiness reports, it never raises
        database = f"error: {type(exc).__name__}"
    map_state = "disabled"
    if state.map_server is not None:
        map_state = "ok"
    ok = database == "ok"
    if not ok:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return {
        "database": database,
        "map": map_state,
        "ready": ok,
        "live_sorties": len(state.manager.live_runs()),
    }
