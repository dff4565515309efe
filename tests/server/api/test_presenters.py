"""Presenters build the API's bodies from rows already read: what each field comes from."""

from __future__ import annotations

from datetime import UTC, datetime

from server.api.presenters import (
    audit_public,
    checkpoint_detail,
    intervention_rates_public,
    online_public,
    revisions_public,
    sortie_public,
    step_public,
)
from server.online import OnlineRetrainer
from storage.codec import encode_action
from storage.db import make_engine, make_sessionmaker
from storage.intervention_stats import (
    CheckpointRate,
    InterventionRates,
    RateCount,
    SortieRate,
)
from storage.models import AuditEvent, Checkpoint, CheckpointStatus, Relabel, Sortie, Step
from storage.models.sorties import DecisionSource
from storage.relabels import Decision, Revision
from storage.sortie_queries import SortieSummary

WHEN = datetime(2026, 5, 1, 12, 0, tzinfo=UTC)
NAMES = {1: "ada", 2: "ann"}


def _step(**overrides: object) -> Step:
    fields: dict[str, object] = {
        "id": 7,
        "sortie_id": 3,
        "t": 4,
        "obs_bits": bytes(32),
        "agent_action": encode_action((1, 1, 0, 1)),
        "human_action": encode_action((0, 1, 2, 1)),
        "executed_action": encode_action((0, 1, 2, 1)),
        "branch_probs": [0.1, 0.2, 0.7] * 4,
        "agent_logp": -1.5,
        "intervened": True,
        "label": 0.5,
        "excluded": False,
        "decided_by_id": 1,
        "decision_source": DecisionSource.HUMAN,
        "x_m": 1.0,
        "y_m": 2.0,
        "z_m": 3.0,
        "yaw_rad": 0.25,
        "done": False,
        "recorded_at": WHEN,
    }
    return Step(**(fields | overrides))


def test_a_step_shows_what_was_recorded_and_its_latest_relabel_as_effective():
    step = _step()
    plain = step_public(step, None, NAMES, None)
    assert plain.agent_action == [1, 1, 0, 1] and plain.human_action == [0, 1, 2, 1]
    assert plain.branch_probs == [[0.1, 0.2, 0.7]] * 4
    assert plain.decided_by == "ada" and plain.decision_source == "human"
    assert plain.pose is not None and (plain.pose.x, plain.pose.yaw) == (1.0, 0.25)
    assert plain.effective.model_dump() == {
        "human_action": [0, 1, 2, 1],
        "intervened": True,
        "label": 0.5,
        "excluded": False,
        "revision": 0,
    }
    relabel = Relabel(
        step_id=7,
        revision=2,
        author_id=2,
        reason="r",
        human_action=None,
        intervened=False,
        label=-1.0,
        excluded=True,
        created_at=WHEN,
    )
    revised = step_public(step, relabel, NAMES, [])
    assert revised.effective.model_dump() == {
        "human_action": None,
        "intervened": False,
        "label": -1.0,
        "excluded": True,
        "revision": 2,
    }
    assert (revised.intervened, revised.label, revised.history) == (True, 0.5, [])


def test_a_step_without_a_whole_pose_or_probabilities_shows_none_of_them():
    bare = step_public(
        _step(z_m=None, branch_probs=None, decided_by_id=None, decision_source=None),
        None,
        NAMES,
        None,
    )
    assert (bare.pose, bare.branch_probs, bare.decided_by, bare.decision_source) == (
        None,
        None,
        None,
        None,
    )


def test_revisions_and_audit_events_name_their_authors():
    history = [
        Revision(0, Decision(None, False, 0.0, False), None, WHEN, None),
        Revision(1, Decision((2, 1, 0, 1), True, 1.0, False), 2, WHEN, "missed"),
    ]
    out = revisions_public(history, NAMES)
    assert [(r.revision, r.author, r.reason, r.human_action) for r in out] == [
        (0, None, None, None),
        (1, "ann", "missed", [2, 1, 0, 1]),
    ]
    event = AuditEvent(id=5, actor_id=1, action="a", target="t", detail=None, created_at=WHEN)
    shown = audit_public(event, NAMES)
    assert (shown.actor, shown.detail) == ("ada", {})
    anonymous = AuditEvent(id=6, actor_id=None, action="b", created_at=WHEN)
    assert audit_public(anonymous, NAMES).actor is None


def test_a_sortie_not_flying_here_is_ended_or_orphaned_with_its_stored_counts():
    sortie = Sortie(
        id=9, ic_seed=4, start_checkpoint_id=2, started_at=WHEN, config={"mode": "veto"}
    )
    summary = SortieSummary(sortie=sortie, vehicle="sim-1", steps=8, interventions=2, reward=3.5)
    orphan = sortie_public(summary, None)
    assert (orphan.state, orphan.live, orphan.t, orphan.checkpoint_id) == ("orphaned", False, 8, 2)
    assert (orphan.intervention_rate, orphan.mode, orphan.preset) == (0.25, "veto", None)
    sortie.ended_at, sortie.notes = WHEN, "stopped by ada"
    ended = sortie_public(summary, None)
    assert (ended.state, ended.stop_reason) == ("ended", "stopped by ada")
    none_yet = SortieSummary(sortie=sortie, vehicle=None, steps=0, interventions=0, reward=None)
    assert sortie_public(none_yet, None).intervention_rate == 0.0


def test_a_checkpoint_detail_carries_its_lineage_and_training_sorties():
    parent = Checkpoint(id=1, method="spar-h", status=CheckpointStatus.RETIRED, sha256="a" * 64)
    child = Checkpoint(
        id=2,
        parent_id=1,
        method="spar-h",
        status=CheckpointStatus.ACTIVE,
        sha256="b" * 64,
        created_at=WHEN,
        gate_report={"passed": False},
        config=None,
        metrics=None,
    )
    detail = checkpoint_detail(child, [parent, child], (11, 12))
    assert (detail.lineage, detail.trained_on, detail.config, detail.metrics) == (
        [1, 2],
        [11, 12],
        {},
        {},
    )
    assert (detail.status, detail.gate_passed, detail.gate_report) == (
        "active",
        False,
        {"passed": False},
    )


def test_rates_list_each_sorties_checkpoints_by_id_with_no_checkpoint_last():
    sortie = SortieRate(
        steps=5,
        reviewed_steps=4,
        interventions=1,
        sortie_id=3,
        started_at=WHEN,
        ended=True,
        by_checkpoint={None: RateCount(1, 1, 0), 7: RateCount(2, 2, 1), 2: RateCount(2, 1, 0)},
    )
    rates = InterventionRates(
        sorties=[sortie],
        checkpoints=[CheckpointRate(4, 3, 1, checkpoint_id=7, method="spar-h", sorties=1)],
    )
    out = intervention_rates_public(rates)
    assert [r.checkpoint_id for r in out.sorties[0].by_checkpoint] == [2, 7, None]
    assert out.sorties[0].rate == 0.25
    assert out.checkpoints[0].model_dump()["rate"] == 1 / 3
    assert out.reviewed_sources == ["human", "scripted"]


def test_online_mode_is_on_with_its_retrainers_cadence_and_jobs_or_off(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'spar.db'}")
    retrainer = OnlineRetrainer(make_sessionmaker(engine), 3, every=5, jobs=[11, 12])
    try:
        on = online_public(3, retrainer)
        assert on.model_dump() == {"sortie_id": 3, "enabled": True, "every": 5, "jobs": [11, 12]}
        off = online_public(3, None, jobs=retrainer.jobs)  # just turned off: its jobs stay
        assert off.model_dump() == {
            "sortie_id": 3,
            "enabled": False,
            "every": None,
            "jobs": [11, 12],
        }
        assert online_public(4, None).jobs == []
    finally:
        retrainer.close()
        engine.dispose()
