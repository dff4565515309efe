"""Online mode per live sortie: ``POST /api/sorties/{id}/online`` turns it on or off."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field

from server.api.params import IdPath
from server.api.schemas import Strict
from server.api.strict_json import StrictJSONRoute
from server.deps import Flier, StateDep
from server.online import DEFAULT_EVERY, OnlineRetrainer

router = APIRouter(tags=["retraining"], route_class=StrictJSONRoute)


class OnlineIn(Strict):
    enabled: bool
    every: Annotated[int, Field(ge=1, le=10_000)] = DEFAULT_EVERY


class OnlinePublic(BaseModel):
    sortie_id: int
    enabled: bool
    every: int | None
    jobs: list[int]


def _retrainers(request: Request) -> dict[int, OnlineRetrainer]:
    # One per sortie with online mode on, kept beside the app's state.
    if not hasattr(request.app.state, "online_retrainers"):
        request.app.state.online_retrainers = {}
    retrainers: dict[int, OnlineRetrainer] = request.app.state.online_retrainers
    return retrainers


@router.get("/sorties/{sortie_id}/online", response_model=OnlinePublic)
def get_online(
    sortie_id: IdPath, principal: Flier, state: StateDep, request: Request
) -> OnlinePublic:
    """Whether online mode is on for this live sortie, every how many steps, and the jobs
    it queued so far. 404 unless the sortie is live."""
    run = state.manager.get(sortie_id)
    if run is None or not run.live:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} is not flying")
    current = _retrainers(request).get(sortie_id)
    if current is None:
        return OnlinePublic(sortie_id=sortie_id, enabled=False, every=None, jobs=[])
    return OnlinePublic(
        sortie_id=sortie_id, enabled=True, every=current.every, jobs=list(current.jobs)
    )


@router.post("/sorties/{sortie_id}/online", response_model=OnlinePublic)
def set_online(
    sortie_id: IdPath, body: OnlineIn, principal: Flier, state: StateDep, request: Request
) -> OnlinePublic:
    """Retrain the product default every ``every`` steps with new interventions (fast gate,
    promoted when it passes), or stop doing so. 404 unless the sortie is live."""
    run = state.manager.get(sortie_id)
    if run is None or not run.live:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} is not flying")
    retrainers = _retrainers(request)
    current = retrainers.pop(sortie_id, None)
    if current is not None:
        if current in run.loop.observers:
            run.loop.observers.remove(current)
        current.close()
    if not body.enabled:
        jobs = current.jobs if current is not None else []
        return OnlinePublic(sortie_id=sortie_id, enabled=False, every=None, jobs=jobs)

    def notice(job_id: int, t: int) -> None:  # the console shows each retrain as it happens
        run.hub.publish_json({"type": "retrain", "job_id": job_id, "t": t})

    retrainer = OnlineRetrainer(
        state.store.sessions,
        sortie_id,
        every=body.every,
        requested_by_id=principal.user_id,
        notice=notice,
        jobs=list(current.jobs) if current is not None else [],
    )
    retrainers[sortie_id] = retrainer
    run.loop.observers.append(retrainer)  # heard from the next step on
    return OnlinePublic(sortie_id=sortie_id, enabled=True, every=body.every, jobs=retrainer.jobs)
