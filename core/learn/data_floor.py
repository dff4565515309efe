"""How much human correction a worker's retrain needs before it may rewrite the policy.

A retrain below the floor is refused, not run: the job fails with the reason and no
candidate is produced. Why a floor at all: SPAR-HA's anchor weights each intervened step
by |A| / |I| (one intervention among 8 steps weighs 7 approvals), and its early stopping
holds out every 1/``holdout_fraction``-th intervention; with fewer than 1/0.2 = 5 there is
no held-out step, nothing stops the update budget's gradient steps, and one correction can
rewrite the policy (the issue's collapse: one intervention in 8 steps, a candidate that
climbs out of the volume on every IC). The product default's floor keeps two held-out
interventions (``product_default.PRODUCT_DEFAULT_MIN_INTERVENTIONS``).
"""

from __future__ import annotations

from collections.abc import Sequence

from core.buffer import HitlBuffer


class TooFewInterventionsError(ValueError):
    """The data holds fewer usable interventions than the floor; nothing was trained."""


def usable_interventions(buffer: HitlBuffer) -> int:
    """Intervened steps a retrain learns from (an excluded step is not one)."""
    return sum(1 for s in buffer.steps() if s.intervened and not s.excluded)


def check_enough_interventions(
    buffer: HitlBuffer, minimum: int, sortie_ids: Sequence[int] = ()
) -> int:
    """The usable intervention count; ``TooFewInterventionsError`` below ``minimum``."""
    n = usable_interventions(buffer)
    if n < minimum:
        where = f" in sorties {list(sortie_ids)}" if sortie_ids else ""
        raise TooFewInterventionsError(
            f"too few interventions to retrain: {n}{where} ({buffer.n_steps} steps), the"
            f" minimum is {minimum}; no candidate was produced. Fly or relabel more, then"
            " queue the retrain again"
        )
    return n
