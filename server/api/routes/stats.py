"""Intervention rates per sortie and per checkpoint (admin): is the drone getting better?"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server.api.presenters import intervention_rates_public
from server.api.retrain_schemas import InterventionRatesPublic
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, SessionDep
from storage.intervention_stats import intervention_rates

router = APIRouter(prefix="/stats", tags=["retraining"], route_class=StrictJSONRoute)


@router.get("/interventions", response_model=InterventionRatesPublic)
def interventions(
    principal: Admin,
    session: SessionDep,
    sorties: Annotated[int, Query(ge=1, le=500)] = 50,
) -> InterventionRatesPublic:
    """Interventions per reviewed step, computed from the stored steps: the latest
    ``sorties`` sorties (oldest first, each split by proposing checkpoint) and every
    checkpoint over those same steps."""
    return intervention_rates_public(intervention_rates(session, last_sorties=sorties))
