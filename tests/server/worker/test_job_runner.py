"""One job through the worker, in process: the candidate, its gate report, and each refusal."""

from __future__ import annotations

import threading
from typing import Any

import pytest
import torch
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from core.learn.gate_settings import GATE_RIVER_SEEDS, gate_specs
from core.model.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
from server.checkpoint_files import load_registered
from server.worker.job_runner import JobOutcome
from server.worker.requests import RetrainRequestError, queue_retrain
from storage.checkpoints import active_checkpoint, get_checkpoint, promote, register_candidate
from storage.checkpoints import trained_on as trained_on_of
from storage.errors import GateNotPassedError
from storage.jobs import cancel_job, get_job
from storage.models import Checkpoint, CheckpointBlob, CheckpointStatus, JobStatus, RetrainJob
from tests.polling import wait_for
from tests.server.worker.conftest import NOVICE, TRAIN_RIVER, Store, make_worker


def _active_id(s: Session) -> int:
    active = active_checkpoint(s)
    assert active is not None
    return active.id


def _result(s: Session, job: RetrainJob) -> Checkpoint:
    assert job.result_checkpoint_id is not None
    return get_checkpoint(s, job.result_checkpoint_id)


def _detail(job: RetrainJob) -> dict[str, Any]:
    assert job.detail is not None
    return job.detail


def _report(checkpoint: Checkpoint) -> dict[str, Any]:
    assert checkpoint.gate_report is not None
    return checkpoint.gate_report


def _run_one(store: Store) -> JobOutcome:
    worker = make_worker(store)
    assert worker.run(exit_when_idle=True) == 1
    return worker.outcomes[0][1]


def test_a_job_stores_a_gated_candidate_with_lineage_progress_and_shadow_figures(store):
    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=store.trained, hyperparams={"epochs": 4})
    assert job.method == "SPAR-Q" and job.config["retrain"]["epochs"] == 4
    assert _run_one(store) is JobOutcome.SUCCEEDED
    with store.sessions() as s:
        done = get_job(s, job.id)
        assert done.status is JobStatus.SUCCEEDED and done.progress == 1.0
        epochs = _detail(done)["epochs"]
        assert [e["epoch"] for e in epochs] == list(range(1, len(epochs) + 1))
        assert all({"loss", "kl", "gate_acceptance"} <= set(e) for e in epochs)
        cand = _result(s, done)
        assert cand.status is CheckpointStatus.CANDIDATE and cand.parent_id == store.novice_id
        assert list(trained_on_of(s, cand.id)) == sorted(store.trained)
        assert cand.path == "" and not store.data_dir.exists()  # in the database, no file
        _, meta = load_registered(s, cand)
        assert meta.sha256 == cand.sha256 and cand.config["job_id"] == job.id
        assert cand.metrics["n_interventions"] > 0
        report = _report(cand)
        names = [c["name"] for c in report["checks"]]
        assert names == [
            "losses_finite",
            "weights_finite",
            "hash",
            "architecture",
            "simulated_reward",
            "simulated_coverage",
            "simulated_safety",
        ]
        assert report["simulated"]["power"]["drop"] == 0.2
        assert _detail(done)["interventions"] == cand.metrics["n_interventions"]
        rivers = {spec["river_seed"] for spec in report["settings"]["specs"]}
        assert TRAIN_RIVER not in rivers and rivers <= set(GATE_RIVER_SEEDS)
        assert report["passed"] == all(c["passed"] for c in report["checks"])
        shadow = report["shadow"]
        assert set(shadow["sortie_ids"]) == set(store.others)  # never the trained ones
        for who in ("candidate", "active"):
            assert shadow[who]["intervened_steps"] > 0
            assert 0.0 <= shadow[who]["agree_intervened"] <= 1.0
        assert _active_id(s) == store.novice_id  # a job never promotes by itself


def test_a_nan_loss_fails_the_job_with_the_reason_and_stores_nothing(store, tmp_path):
    net, _ = load_checkpoint(NOVICE)
    with torch.no_grad():
        next(net.reward_head.parameters()).fill_(float("nan"))
    path = tmp_path / "nan.pt"
    sha = save_checkpoint(path, net, CheckpointMeta(method="broken"))
    with store.sessions() as s:
        bad = register_candidate(s, method="broken", config={}, sha256=sha, path=str(path))
        job = queue_retrain(s, sortie_ids=store.trained, method="SPAR-H", parent_id=bad.id)
        before = s.scalar(select(func.count()).select_from(Checkpoint))
    assert _run_one(store) is JobOutcome.FAILED
    with store.sessions() as s:
        failed = get_job(s, job.id)
        assert failed.status is JobStatus.FAILED
        reason = "retrain diverged: SPAR-R reward BT is nan at epoch 1"
        assert (failed.error or "").startswith(reason)
        assert s.scalar(select(func.count()).select_from(Checkpoint)) == before
        assert _active_id(s) == store.novice_id


def test_a_cancelled_job_stops_at_the_next_epoch(store):
    with store.sessions() as s:
        job = queue_retrain(
            s, sortie_ids=store.trained, method="SPAR-H", hyperparams={"epochs": 20_000}
        )
    worker = make_worker(store)
    thread = threading.Thread(target=worker.run, kwargs={"exit_when_idle": True})
    thread.start()
    with store.sessions() as s:
        wait_for(
            lambda: (get_job(s, job.id).detail or {}).get("epoch", 0) >= 2,
            30,
            "the job to report its second epoch",
            interval_s=0.02,
        )
        cancel_job(s, job.id)
    thread.join(timeout=30)
    assert not thread.is_alive()
    assert worker.outcomes == [(job.id, JobOutcome.CANCELLED)]
    with store.sessions() as s:
        cancelled = get_job(s, job.id)
        assert cancelled.status is JobStatus.CANCELLED and cancelled.result_checkpoint_id is None
        assert _detail(cancelled)["epoch"] < 20_000


def test_a_corrupt_candidate_fails_the_gate_and_cannot_be_promoted(store, monkeypatch):
    import server.worker.job_runner as job_runner

    real_register = job_runner.register_candidate

    def register_then_corrupt(session, **kw):
        row = real_register(session, **kw)
        raw = bytearray(kw["data"])
        raw[-10] ^= 0xFF  # a flipped bit in the stored blob after the write
        session.execute(
            update(CheckpointBlob)
            .where(CheckpointBlob.checkpoint_id == row.id)
            .values(data=bytes(raw))
        )
        session.commit()
        return row

    monkeypatch.setattr(job_runner, "register_candidate", register_then_corrupt)
    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=store.trained, hyperparams={"epochs": 2})
    assert _run_one(store) is JobOutcome.SUCCEEDED
    with store.sessions() as s:
        cand = _result(s, get_job(s, job.id))
        report = _report(cand)
        assert not report["passed"] and report["simulated"] is None  # never flown
        assert any(f.startswith("hash: ") and "sha256 mismatch" in f for f in report["failures"])
        with pytest.raises(GateNotPassedError, match="sha256 mismatch"):
            promote(s, cand.id)
        assert _active_id(s) == store.novice_id


@pytest.mark.parametrize(
    ("request_kw", "reason"),
    [
        ({"method": "SPAR-X"}, "unknown method 'SPAR-X'"),
        ({"hyperparams": {"epochs": 0}}, "epochs must be an int >= 1"),
        ({"hyperparams": {"lr": "fast"}}, "lr must be a finite float"),
        ({"hyperparams": {"lr": float("nan")}}, "lr must be a finite float"),
        ({"hyperparams": {"gama": 0.9}}, "unknown hyperparameters ['gama']"),
        ({"hyperparams": {"epochs": 10_000, "steps_per_epoch": 10}}, "exceeds 20000"),
        ({"parent_id": 424242}, "checkpoint 424242 does not exist"),
        ({"sortie_ids": [424242]}, "sorties [424242] do not exist"),
        ({"sortie_ids": []}, "at least one sortie"),
    ],
)
def test_a_bad_request_is_refused_with_the_reason_and_nothing_is_queued(store, request_kw, reason):
    kw = {"sortie_ids": store.trained, **request_kw}
    with store.sessions() as s:
        with pytest.raises(RetrainRequestError) as exc:
            queue_retrain(s, **kw)
        assert reason in str(exc.value)
        from storage.jobs import list_jobs

        assert list(list_jobs(s)) == []


def test_a_long_job_keeps_the_latest_epochs_for_its_loss_curve(store):
    from core.learn import EpochReport
    from server.worker.job_runner import MAX_EPOCH_RECORDS, _Progress
    from storage.jobs import claim_next_job

    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=store.trained)
        assert claim_next_job(s, worker="w") is not None
        progress = _Progress(s, job.id, None)
        n = MAX_EPOCH_RECORDS + 100
        for e in range(1, n + 1):
            progress.epoch(EpochReport(e, n, 1.0, 0.5, 0.5, 0.01, 0.9))
        kept = _detail(get_job(s, job.id))["epochs"]
    assert len(kept) == MAX_EPOCH_RECORDS and kept[-1]["epoch"] == n and kept[0]["epoch"] == 101


def test_online_jobs_fly_each_checkpoint_once_and_build_no_river_in_a_job(store, monkeypatch):
    """Jobs promoted one after the other (online mode): the active's flights were made
    before the first claim (with the gate's river), and the second job's reference is the
    first job's candidate, whose flights the first gate already made."""
    from core.learn import rollout, validation_gate
    from server.worker import Worker, WorkerSettings
    from tests.server.worker.conftest import PASSING_GATE

    settings = WorkerSettings(name="w-online", poll_s=0.05, gate=PASSING_GATE)
    worker = Worker(store.engine, store.data_dir, settings)
    worker.runner.prepare()  # as run() does before its first claim
    specs = tuple(gate_specs(PASSING_GATE))
    with store.sessions() as s:
        novice_sha = get_checkpoint(s, store.novice_id).sha256
    assert (
        validation_gate.flight_key(novice_sha, specs, PASSING_GATE) in worker.runner._active_evals
    )
    built: list[int] = []
    real_env = rollout.RiverEnv

    def counting_env(config, **kw):
        built.append(config.river_seed)
        return real_env(config, **kw)

    flown: list[str] = []
    real_fly = validation_gate.fly_specs

    def counting_fly(factory, net, specs, settings, name, **kw):
        flown.append(name)
        return real_fly(factory, net, specs, settings, name, **kw)

    monkeypatch.setattr(rollout, "RiverEnv", counting_env)
    monkeypatch.setattr(validation_gate, "fly_specs", counting_fly)
    results = []
    for _ in range(2):
        with store.sessions() as s:
            job = queue_retrain(
                s,
                sortie_ids=store.others,  # no gate river among them: the gate flies river 900
                hyperparams={"epochs": 2},
                auto_promote=True,
            )
        assert worker.run(exit_when_idle=True) == 1
        with store.sessions() as s:
            results.append(_result(s, get_job(s, job.id)))
    assert flown == ["candidate", "candidate"]
    assert built == []
    first, second = results
    assert second.parent_id == first.id
    with store.sessions() as s:
        assert _active_id(s) == second.id
    # What the cache holds for the first candidate is what flying it as the active gives.
    cached = worker.runner._active_evals[
        validation_gate.flight_key(first.sha256, specs, PASSING_GATE)
    ]
    with store.sessions() as s:
        net, _ = load_registered(s, get_checkpoint(s, first.id))
    factory = rollout.make_env_factory(PASSING_GATE.preset)
    monkeypatch.setattr(rollout, "RiverEnv", real_env)
    assert real_fly(factory, net, specs, PASSING_GATE, "active") == cached


def test_too_few_interventions_fail_the_job_with_the_reason_and_no_candidate(store, world):
    """The issue's retrain: a short sortie with a handful of interventions. The floor
    refuses it before anything is trained."""
    from storage.recorder import SortieRecorder
    from tests.storage.rollouts import record_rollout, synthetic_rollout

    tiny = record_rollout(
        SortieRecorder(store.engine),
        synthetic_rollout(seed=9, n_steps=8),
        vehicle_id=world.vehicle_id,
    )
    with store.sessions() as s:
        job = queue_retrain(s, sortie_ids=[tiny])
        before = s.scalar(select(func.count()).select_from(Checkpoint))
    assert make_worker(store).settings.min_interventions == 10  # the product default's
    assert _run_one(store) is JobOutcome.FAILED
    with store.sessions() as s:
        failed = get_job(s, job.id)
        assert failed.status is JobStatus.FAILED and failed.result_checkpoint_id is None
        error = failed.error or ""
        assert error.startswith("too few interventions to retrain: ") and "minimum is 10" in error
        assert f"sorties [{tiny}]" in error and "no candidate was produced" in error
        assert s.scalar(select(func.count()).select_from(Checkpoint)) == before
        assert _active_id(s) == store.novice_id


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_online_path_never_promotes_a_broken_candidate(store, monkeypatch):
    """Online jobs (auto-promote) whose retrain returns each broken candidate, through the
    worker's full gate: every one is gated, fails, and the novice stays active."""
    from core.model.checkpoint import Checkpoint as Loaded
    from server.worker import job_runner
    from tests.core.learn.broken_policies import BROKEN

    novice, _ = load_checkpoint(NOVICE)
    real_retrain = job_runner.retrain
    queue: list[str] = []

    def broken_retrain(parent, buffer, method, config, **kw):
        trained, stats = real_retrain(parent, buffer, method, config, **kw)
        return Loaded(BROKEN[queue.pop(0)](novice), trained.meta), stats

    monkeypatch.setattr(job_runner, "retrain", broken_retrain)
    from server.worker import Worker, WorkerSettings

    worker = Worker(store.engine, store.data_dir, WorkerSettings(name="w-full"))  # FULL_GATE
    for name in sorted(BROKEN):
        queue.append(name)
        with store.sessions() as s:
            job = queue_retrain(s, sortie_ids=store.trained, auto_promote=True)
        assert worker.run(exit_when_idle=True) == 1
        with store.sessions() as s:
            done = get_job(s, job.id)
            assert done.status is JobStatus.SUCCEEDED, (name, done.error)
            report = _report(_result(s, done))
            assert not report["passed"], (name, report["simulated"])
            assert report["settings"]["n_rivers"] == 16  # the full gate
            assert (
                _detail(done).get("promoted") is None and "promoted" not in _detail(done)["stage_s"]
            )
            assert _active_id(s) == store.novice_id, name


def test_a_recent_promotion_holds_a_pass_that_is_not_decisive(store, monkeypatch):
    """Online, within promote_every steps of the last promotion: a candidate the gate
    passed without decisive evidence stays a candidate, with the reason in the job."""
    from core.model.checkpoint import Checkpoint as Loaded
    from server.worker import Worker, WorkerSettings, job_runner
    from tests.server.worker.conftest import PASSING_GATE

    novice, _ = load_checkpoint(NOVICE)

    def same_weights(parent, buffer, method, config, **kw):  # passes, never decisively
        trained, stats = real_retrain(parent, buffer, method, config, **kw)
        return Loaded(novice, trained.meta), stats

    real_retrain = job_runner.retrain
    monkeypatch.setattr(job_runner, "retrain", same_weights)
    worker = Worker(store.engine, store.data_dir, WorkerSettings(name="w-hold", gate=PASSING_GATE))
    with store.sessions() as s:
        held = queue_retrain(
            s, sortie_ids=store.trained, auto_promote=True, promote_only_if_decisive=True
        )
        free = queue_retrain(s, sortie_ids=store.trained, auto_promote=True)
    assert worker.run(exit_when_idle=True) == 2
    with store.sessions() as s:
        first, second = get_job(s, held.id), get_job(s, free.id)
        assert _report(_result(s, first))["passed"] and not _report(_result(s, first))["decisive"]
        assert _detail(first)["stage"] == "held" and _detail(first)["promoted"] is False
        assert "not decisively better" in _detail(first)["held_reason"]
        assert _result(s, first).status is CheckpointStatus.CANDIDATE
        assert _detail(second)["promoted"] is True and _active_id(s) == second.result_checkpoint_id


def test_the_warm_up_skips_an_active_checkpoint_it_cannot_load(store, tmp_path, caplog):
    missing = tmp_path / "gone.pt"
    with store.sessions() as s:
        row = register_candidate(s, method="import", config={}, sha256="ab" * 32, path=str(missing))
        promote(s, row.id)
    worker = make_worker(store)
    worker.runner.prepare()  # the worker still starts: jobs report the problem themselves
    assert worker.runner._active_evals == {}
    assert "gate warm-up skipped" in caplog.text and "gone.pt" in caplog.text
