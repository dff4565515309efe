"""Queries in the store: recorded with the step, refused when malformed, rebuilt into the
buffer as weighted demonstrations, filtered, relabelled, counted per sortie; migration 0007."""

from __future__ import annotations

import numpy as np
import pytest
from alembic import command
from sqlalchemy import Engine, inspect, text
from sqlalchemy.orm import Session

from storage.dataset import build_buffer
from storage.errors import InvalidRecordError
from storage.label_stats import sortie_labels
from storage.migrate import alembic_config, current_revision, head_revision, upgrade
from storage.models import Step
from storage.models.sorties import DecisionSource
from storage.recorder import QueryRecord, SortieRecorder, StepRecord
from storage.relabels import relabel_step
from storage.sorties import step_page
from tests.storage.conftest import World

AGENT, UP, YAW = (1, 1, 0, 1), (0, 1, 1, 1), (1, 0, 1, 1)
HUMAN = DecisionSource.HUMAN


def _step(t: int, kind: str, user_id: int | None = None) -> StepRecord:
    """``kind``: approve, override, answer (demonstrated UP), skip (then approved)."""
    human = {"override": YAW, "answer": UP}.get(kind)
    query = None
    if kind in ("answer", "skip"):
        answer = "demonstrated" if kind == "answer" else "skipped"
        query = QueryRecord(rule="Q2", score=0.7, probability=0.25, answer=answer, latency_ms=812.0)
    return StepRecord(
        t=t,
        obs=np.zeros(256, dtype=np.uint8),
        agent_action=AGENT,
        human_action=human,
        executed_action=human if human is not None else AGENT,
        intervened=kind == "override",
        decision_source=HUMAN,
        decided_by_id=user_id,
        query=query,
    )


KINDS = ["approve", "answer", "approve", "override", "skip", "answer", "approve"]


def _fly(engine: Engine, world: World, kinds: list[str] = KINDS) -> int:
    recorder = SortieRecorder(engine)
    sortie_id = recorder.start_sortie(
        vehicle_id=world.vehicle_id,
        scenario_id=world.scenario_id,
        config={"queries": {"rule": "Q2", "label_budget": 150, "min_gap": 1}},
    )
    for t, kind in enumerate(kinds):  # one committed step each, as the runner records
        recorder.record_step(sortie_id, _step(t, kind, world.overseer.id))
    return sortie_id


def test_a_query_is_stored_with_its_step_and_rebuilds_as_a_weighted_demonstration(
    engine: Engine, session: Session, world: World
) -> None:
    sortie_id = _fly(engine, world)
    row = session.query(Step).filter_by(sortie_id=sortie_id, t=1).one()
    assert (row.query_rule, row.query_score, row.query_probability) == ("Q2", 0.7, 0.25)
    assert (row.query_answer, row.query_latency_ms) == ("demonstrated", 812.0)
    assert row.decided_by_id == world.overseer.id and not row.intervened
    buffer = build_buffer(session, [sortie_id])
    steps = buffer.episodes[0]
    assert [s.demonstrated for s in steps] == [k == "answer" for k in KINDS]
    assert steps[1].human_action == UP and steps[1].executed_action == UP
    assert steps[1].label_weight == pytest.approx(4.0)  # 1 / 0.25
    assert not steps[4].demonstrated and steps[4].label_weight == 0.0  # a skip is no label
    assert buffer.n_demonstrations == 2 and buffer.n_labels == 3


@pytest.mark.parametrize(
    "change, reason",
    [
        ({"query": QueryRecord(rule="Q2", score=0.1, probability=0.0, answer="skipped")}, "(0, 1]"),
        ({"query": QueryRecord(rule="Q2", score=0.1, probability=0.5, answer="maybe")}, "answer"),
        ({"query": QueryRecord(rule="", score=0.1, probability=0.5, answer="skipped")}, "rule"),
        (
            {
                "query": QueryRecord(
                    rule="Q1", score=float("nan"), probability=0.5, answer="skipped"
                )
            },
            "finite",
        ),
    ],
)
def test_malformed_queries_are_refused_and_nothing_is_stored(
    engine: Engine, session: Session, world: World, change: dict, reason: str
) -> None:
    from dataclasses import replace

    recorder = SortieRecorder(engine)
    sortie_id = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
    with pytest.raises(InvalidRecordError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        recorder.record_step(sortie_id, replace(_step(0, "skip"), **change))
    assert step_page(session, sortie_id, offset=0, limit=10)[1] == 0


def test_an_answer_that_is_also_an_override_or_flies_the_proposal_is_refused(
    engine: Engine, world: World
) -> None:
    from dataclasses import replace

    recorder = SortieRecorder(engine)
    sortie_id = recorder.start_sortie(vehicle_id=world.vehicle_id, scenario_id=world.scenario_id)
    answer = _step(0, "answer")
    with pytest.raises(InvalidRecordError, match="no override"):
        recorder.record_step(sortie_id, replace(answer, intervened=True))
    with pytest.raises(InvalidRecordError, match="executed action"):
        recorder.record_step(sortie_id, replace(answer, executed_action=AGENT))
    # Without its query an approved step cannot fly a motion of its own (the old rule).
    with pytest.raises(InvalidRecordError, match="agent's"):
        recorder.record_step(sortie_id, replace(answer, query=None))


def test_the_database_itself_refuses_a_demonstration_that_is_not_flown(
    engine: Engine, world: World
) -> None:
    sortie_id = _fly(engine, world, ["answer"])
    with engine.connect() as conn:  # straight past the recorder's checks: the CHECK holds
        copy = "INSERT INTO steps (sortie_id, t, obs_bits, agent_action, human_action,"
        copy += " executed_action, agent_logp, intervened, label, done, excluded, recorded_at,"
        copy += " query_rule, query_probability, query_answer) SELECT sortie_id, 1, obs_bits,"
        copy += " agent_action, human_action, agent_action + 1, agent_logp, intervened, label,"
        copy += " done, excluded, recorded_at, query_rule, :p, query_answer FROM steps"
        copy += " WHERE sortie_id = :s"
        for p in (0.5, 1.5):  # executed != human; then a probability out of (0, 1]
            with pytest.raises(Exception, match=r"(?i)check"):
                conn.execute(text(copy), {"s": sortie_id, "p": p})
            conn.rollback()


def test_annotators_filter_queries_and_relabel_them_like_any_decision(
    engine: Engine, session: Session, world: World
) -> None:
    sortie_id = _fly(engine, world)
    page = lambda q: [s.t for s in step_page(session, sortie_id, offset=0, limit=50, query=q)[0]]  # noqa: E731
    assert page("asked") == [1, 4, 5]
    assert page("demonstrated") == [1, 5] and page("skipped") == [4]
    assert page("not_asked") == [0, 2, 3, 6]
    with pytest.raises(ValueError, match="one of"):
        page("some")
    step1, step4, step5 = (
        session.query(Step).filter_by(sortie_id=sortie_id, t=t).one() for t in (1, 4, 5)
    )
    a = world.annotator.id
    relabel_step(session, step_id=step1.id, author_id=a, reason="meant yaw", human_action=YAW)
    relabel_step(session, step_id=step4.id, author_id=a, reason="could tell", human_action=UP)
    relabel_step(session, step_id=step5.id, author_id=a, reason="wrong", human_action=None)
    steps = build_buffer(session, [sortie_id]).episodes[0]
    assert steps[1].demonstrated and steps[1].human_action == YAW  # the motion, revised
    assert steps[1].executed_action == UP  # what flew stays
    assert steps[4].demonstrated and steps[4].query_probability == 0.25  # a skip answered
    assert not steps[5].demonstrated and not steps[5].is_label  # cleared: no label


def test_labels_per_sortie_count_interventions_answers_skips_and_approvals(
    engine: Engine, session: Session, world: World
) -> None:
    sortie_id = _fly(engine, world)
    (labels,) = sortie_labels(session)
    assert labels.sortie_id == sortie_id and labels.steps == len(KINDS)
    assert (labels.query_rule, labels.label_budget) == ("Q2", 150)
    assert (labels.interventions, labels.queries_answered, labels.queries_skipped) == (1, 2, 1)
    assert labels.queries_asked == 3 and labels.labels == 3
    assert labels.approvals == 4  # t=0, 2, 6 and the skipped step t=4, approved after
    with pytest.raises(ValueError):
        sortie_labels(session, last_sorties=0)


def test_0007_downgrades_when_no_query_is_stored_and_refuses_when_one_is(
    db_url: str, engine: Engine, world: World
) -> None:
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, "0006")
    assert current_revision(engine) == "0006"
    assert "query_rule" not in {c["name"] for c in inspect(engine).get_columns("steps")}
    assert upgrade(engine) == head_revision()
    _fly(engine, world, ["approve", "answer"])
    with pytest.raises(RuntimeError, match="below 0007"), engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, "0006")
    assert current_revision(engine) == head_revision()
