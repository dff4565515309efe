"""Intervention rates per sortie and per checkpoint (admin): is the drone getting better?"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from server.api.retrain_schemas import (
    CheckpointRatePublic,
    InterventionRatesPublic,
    RatePublic,
    SortieRatePublic,
)
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, SessionDep
from storage.intervention_stats import REVIEWED_SOURCES, RateCount, intervention_rates

router = APIRouter(prefix="/stats", tags=["retraining"], route_class=StrictJSONRoute)


def _rate(c: RateCount) -> dict[str, Any]:
    return {
        "steps": c.steps,
        "reviewed_steps": c.reviewed_steps,
        "interventions": c.interventions,
        "rate": c.rate,
    }


@router.get("/interventions", response_model=InterventionRatesPublic)
def interventions(
    principal: Admin,
    session: SessionDep,
    sorties: Annotated[int, Query(ge=1, le=500)] = 50,
) -> InterventionRatesPublic:
    """Interventions per reviewed step, computed from the stored steps: the latest
    ``sorties`` sorties (oldest first, each split by proposing checkpoint) and every
    checkpoint over those same steps."""
    rates = intervention_rates(session, last_sorties=sorties)
    return InterventionRatesPublic(
        reviewed_sources=[str(s) for s in REVIEWED_SOURCES],
        sorties=[
            SortieRatePublic(
                sortie_id=s.sortie_id,
                started_at=s.started_at,
                ended=s.ended,
                **_rate(s),
                by_checkpoint=[
                    RatePublic(checkpoint_id=cid, **_rate(c))
                    for cid, c in sorted(
                        s.by_checkpoint.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)
                    )
                ],
            )
            for s in rates.sorties
        ],
        checkpoints=[
            CheckpointRatePublic(
                checkpoint_id=c.checkpoint_id, method=c.method, sorties=c.sorties, **_rate(c)
            )
            for c in rates.checkpoints
        ],
    )
