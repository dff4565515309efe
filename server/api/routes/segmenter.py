"""The OpenCV water segmenter's parameters (admin): read them, change some, reset them.

New sorties on real video fly with the values current when they are created, and store
them with their config; a change never reaches a sortie already flying.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from core.perception.water_segmenter import SegmenterParamsError
from server.api.presenters import segmenter_params_public
from server.api.schemas import SegmenterParamsIn, SegmenterParamsOut
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, SessionDep, StateDep
from server.segmenter_settings import SegmenterSettings
from storage.audit import record_audit

router = APIRouter(prefix="/segmenter", tags=["segmenter"], route_class=StrictJSONRoute)
TARGET = "segmenter:opencv-water"  # the audit trail's name for these settings


def _settings(state: StateDep) -> SegmenterSettings:
    settings = state.manager.segmenter_settings
    assert settings is not None  # the app always gives its manager one
    return settings


@router.get("", response_model=SegmenterParamsOut)
def get_params(principal: Admin, state: StateDep) -> SegmenterParamsOut:
    """The current values, where they come from, the environment's, and each field's range."""
    return segmenter_params_public(_settings(state))


@router.put("", response_model=SegmenterParamsOut)
def update_params(
    body: SegmenterParamsIn, principal: Admin, session: SessionDep, state: StateDep
) -> SegmenterParamsOut:
    """Change the fields given (the others keep their values); 422 with the reason when a
    value is out of range, nothing changed then."""
    settings = _settings(state)
    changes = body.model_dump(exclude_none=True)
    if not changes:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "no parameter given")
    before = settings.get().as_dict()
    try:
        after = settings.update(changes).as_dict()
    except SegmenterParamsError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    record_audit(
        session,
        action="segmenter.update",
        actor_id=principal.user_id,
        target=TARGET,
        detail={k: {"from": before[k], "to": after[k]} for k in after if before[k] != after[k]},
    )
    return segmenter_params_public(settings)


@router.post("/reset", response_model=SegmenterParamsOut)
def reset_params(principal: Admin, session: SessionDep, state: StateDep) -> SegmenterParamsOut:
    """Back to the environment's values (``SPAR_SEGMENTER_PARAMS`` or the defaults)."""
    settings = _settings(state)
    settings.reset()
    record_audit(session, action="segmenter.reset", actor_id=principal.user_id, target=TARGET)
    return segmenter_params_public(settings)
