"""Intervention rates per sortie and per checkpoint, counted from the stored steps: only
reviewed steps (an overseer or the scripted one decided) enter the rate."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from storage.checkpoints import register_candidate
from storage.intervention_stats import intervention_rates
from storage.models.sorties import DecisionSource
from storage.recorder import SortieRecorder, StepRecord
from tests.storage.conftest import World

HUMAN, SCRIPTED, AUTO, TIMEOUT = (
    DecisionSource.HUMAN,
    DecisionSource.SCRIPTED,
    DecisionSource.AUTO,
    DecisionSource.TIMEOUT,
)


def _step(
    t: int, source: DecisionSource, intervened: bool, checkpoint_id: int | None
) -> StepRecord:
    action = (1, 1, 0, 1)
    return StepRecord(
        t=t,
        obs=np.zeros(256, dtype=np.uint8),
        agent_action=action,
        human_action=(1, 0, 1, 1) if intervened else None,
        executed_action=(1, 0, 1, 1) if intervened else action,
        intervened=intervened,
        checkpoint_id=checkpoint_id,
        decision_source=source,
    )


def _fly(engine: Engine, world: World, steps: list[tuple[DecisionSource, bool, int | None]]) -> int:
    recorder = SortieRecorder(engine)
    sortie_id = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
    recorder.record_steps(sortie_id, [_step(t, *s) for t, s in enumerate(steps)])
    return sortie_id


def _checkpoint(session: Session, method: str, parent_id: int | None = None) -> int:
    sha = f"{method}-{parent_id}".encode().hex().ljust(64, "0")[:64]
    row = register_candidate(
        session, method=method, config={}, sha256=sha, path=f"/x/{method}.pt", parent_id=parent_id
    )
    return row.id


def test_rates_count_reviewed_steps_per_sortie_and_per_proposing_checkpoint(
    engine: Engine, session: Session, world: World
) -> None:
    a = _checkpoint(session, "novice")
    b = _checkpoint(session, "SPAR-HA", parent_id=a)
    # Sortie 1 on a: 4 reviewed steps, 2 overrides; an auto and a timeout step, unreviewed.
    first = _fly(
        engine,
        world,
        [
            *[(HUMAN, True, a), (HUMAN, False, a), (SCRIPTED, True, a), (HUMAN, False, a)],
            *[(AUTO, False, a), (TIMEOUT, False, a)],
        ],
    )
    # Sortie 2 swapped a -> b mid-flight: 2 reviewed on a (1 override), 3 on b (none).
    second = _fly(
        engine,
        world,
        [
            *[(HUMAN, True, a), (HUMAN, False, a), (HUMAN, False, b), (HUMAN, False, b)],
            (SCRIPTED, False, b),
        ],
    )
    empty = SortieRecorder(engine).start_sortie(vehicle_id=world.vehicle_id)  # no steps: left out

    rates = intervention_rates(session)
    assert [s.sortie_id for s in rates.sorties] == [first, second]
    s1, s2 = rates.sorties
    assert (s1.steps, s1.reviewed_steps, s1.interventions, s1.rate) == (6, 4, 2, 0.5)
    assert (s2.steps, s2.reviewed_steps, s2.interventions) == (5, 5, 1)
    assert s2.rate == pytest.approx(0.2)
    assert {k: (c.reviewed_steps, c.interventions) for k, c in s2.by_checkpoint.items()} == {
        a: (2, 1),
        b: (3, 0),
    }
    assert s2.by_checkpoint[b].rate == 0.0
    by_ckpt = {c.checkpoint_id: c for c in rates.checkpoints}
    assert [c.checkpoint_id for c in rates.checkpoints] == [a, b]
    assert (by_ckpt[a].steps, by_ckpt[a].reviewed_steps, by_ckpt[a].interventions) == (8, 6, 3)
    assert by_ckpt[a].sorties == 2 and by_ckpt[a].method == "novice"
    assert (by_ckpt[b].reviewed_steps, by_ckpt[b].interventions, by_ckpt[b].sorties) == (3, 0, 1)
    assert by_ckpt[b].method == "SPAR-HA"
    assert empty not in [s.sortie_id for s in rates.sorties]


def test_the_window_keeps_the_latest_sorties_and_both_views_count_the_same_steps(
    engine: Engine, session: Session, world: World
) -> None:
    a = _checkpoint(session, "novice")
    ids = [_fly(engine, world, [(HUMAN, i % 2 == 0, a)] * (i + 1)) for i in range(4)]
    rates = intervention_rates(session, last_sorties=2)
    assert [s.sortie_id for s in rates.sorties] == ids[2:]
    assert [s.rate for s in rates.sorties] == [1.0, 0.0]
    (only,) = rates.checkpoints
    assert (only.steps, only.interventions, only.sorties) == (3 + 4, 3, 2)


def test_unreviewed_only_and_no_checkpoint_have_no_rate(
    engine: Engine, session: Session, world: World
) -> None:
    sid = _fly(engine, world, [(AUTO, False, None), (TIMEOUT, False, None)])
    rates = intervention_rates(session)
    (s,) = rates.sorties
    assert s.sortie_id == sid and s.steps == 2 and s.reviewed_steps == 0 and s.rate is None
    (c,) = rates.checkpoints
    assert c.checkpoint_id is None and c.method is None and c.rate is None
    assert intervention_rates(session, last_sorties=1).sorties[0].sortie_id == sid
    with pytest.raises(ValueError, match="last_sorties must be >= 1"):
        intervention_rates(session, last_sorties=0)


def test_an_empty_store_has_no_rates(session: Session) -> None:
    rates = intervention_rates(session)
    assert rates.sorties == [] and rates.checkpoints == []
