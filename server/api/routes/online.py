"""Online mode per live sortie: ``POST /api/sorties/{id}/online`` turns it on or off."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.api.params import IdPath
from server.api.presenters import online_public
from server.api.retrain_schemas import OnlineIn, OnlinePublic
from server.api.strict_json import StrictJSONRoute
from server.deps import Flier, StateDep
from server.online import OnlineRetrainer
from server.sorties.run import SortieRun

router = APIRouter(tags=["retraining"], route_class=StrictJSONRoute)


def _flying(state: StateDep, sortie_id: int) -> SortieRun:
    run = state.manager.get(sortie_id)
    if run is None or not run.live:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} is not flying")
    return run


@router.get("/sorties/{sortie_id}/online", response_model=OnlinePublic)
def get_online(sortie_id: IdPath, principal: Flier, state: StateDep) -> OnlinePublic:
    """Whether online mode is on for this live sortie, every how many steps, and the jobs
    it queued so far. 404 unless the sortie is live."""
    _flying(state, sortie_id)
    return online_public(sortie_id, state.online_retrainers.get(sortie_id))


@router.post("/sorties/{sortie_id}/online", response_model=OnlinePublic)
def set_online(
    sortie_id: IdPath, body: OnlineIn, principal: Flier, state: StateDep
) -> OnlinePublic:
    """Retrain the product default every ``every`` steps with new interventions (fast gate,
    promoted when it passes), or stop doing so. 404 unless the sortie is live."""
    run = _flying(state, sortie_id)
    current = state.online_retrainers.pop(sortie_id, None)
    if current is not None:
        if current in run.loop.observers:
            run.loop.observers.remove(current)
        current.close()
    if not body.enabled:
        return online_public(sortie_id, None, jobs=current.jobs if current is not None else [])

    def notice(job_id: int, t: int) -> None:  # the console shows each retrain as it happens
        run.hub.publish_json({"type": "retrain", "job_id": job_id, "t": t})

    retrainer = OnlineRetrainer(
        state.store.sessions,
        sortie_id,
        every=body.every,
        requested_by_id=principal.user_id,
        notice=notice,
        jobs=list(current.jobs) if current is not None else [],
        # The fast path: this sortie's own candidates, fast-checked, swapped into it alone.
        slot=run.loop.policy,
        data_dir=state.store.data_dir,
    )
    state.online_retrainers[sortie_id] = retrainer
    run.loop.observers.append(retrainer)  # heard from the next step on
    return online_public(sortie_id, retrainer)
