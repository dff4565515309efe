"""One retrain job, start to end: dataset -> retrain -> candidate (in the store) -> gate.

The job's rows are read and written through ``storage`` only, the learning through
``core`` only; this module sequences them and turns every refusal into a failed job
with its reason (the worker never crashes on a bad job). Progress goes into the job as
it happens: the stage, per epoch the losses, the KL and the FOCOPS gate acceptance, and
the gate's looks.

Refusals with a reason: data with fewer usable interventions than the job's floor
(``core.learn.data_floor``; no candidate is produced), a parent that does not load.
A retry of a job whose worker died after registering its candidate reuses that
candidate (or discards it when it is unusable): one job, one checkpoint.

Checkpoints go through the store only (``server.checkpoint_files``): the candidate's bytes
are registered in the database with its row, parents and references are read from it,
sha256-checked. The worker's data directory holds nothing another host needs.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from core.learn import EmptyBufferError, EpochReport, RetrainConfigError, RetrainDivergedError
from core.learn.data_floor import TooFewInterventionsError, check_enough_interventions
from core.learn.gate_settings import FULL_GATE, GateSettings, gate_specs
from core.learn.job_spec import RetrainSpec, resolve_retrain_spec
from core.learn.methods import UnknownMethodError
from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS
from core.learn.retrain import retrain
from core.learn.rollout import EnvFactory, make_env_factory
from core.learn.validation_gate import ActiveEvalCache, GateReport, reference_flights, run_gate
from core.model import RiverNet
from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import CheckpointError, checkpoint_bytes
from server.checkpoint_files import CheckpointFileError, load_registered, registered_bytes
from storage.checkpoint_blobs import legacy_file, stored_bytes
from storage.checkpoints import (
    active_checkpoint,
    discard_candidate,
    get_checkpoint,
    job_candidates,
    lineage,
    promote,
    register_candidate,
    reload_checkpoint,
    set_gate_report,
    trained_on,
)
from storage.dataset import (
    build_buffer,
    build_shadow_episodes,
    recent_sorties,
    sortie_river_seeds,
)
from storage.errors import StorageError
from storage.jobs import fail_job, get_job, report_progress, succeed_job
from storage.models import Checkpoint, CheckpointStatus, JobStatus, RetrainJob

__all__ = ["JobOutcome", "JobRunner"]

log = logging.getLogger(__name__)

# Share of the progress bar each stage ends at (the retrain fills the part before TRAINED).
LOADED, TRAINED, STORED, GATED = 0.05, 0.75, 0.8, 0.99
# Epoch records kept in the job for the loss curve: the latest ones, so that a long job's
# progress row (rewritten every epoch) stays small.
MAX_EPOCH_RECORDS = 500


class JobOutcome(StrEnum):
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"
    LOST = "lost"  # the lease went to someone else; this worker walks away


class JobCancelledError(Exception):
    """The job was cancelled (or taken from this worker); stop at the next epoch."""


class JobRefusedError(Exception):
    """The job cannot run as asked; the message is the reason stored with it."""


@dataclass
class JobRunner:
    """Runs jobs for one worker; keeps what can be reused between jobs (rivers, flights)."""

    sessions: sessionmaker[Session]
    data_dir: Path
    worker: str
    gate: GateSettings = FULL_GATE
    min_interventions: int = PRODUCT_DEFAULT_MIN_INTERVENTIONS  # core.learn.data_floor
    _env_factories: dict[str, EnvFactory] = field(default_factory=dict)
    _active_evals: ActiveEvalCache = field(default_factory=dict)
    _nets: dict[str, RiverNet] = field(default_factory=dict)

    @property
    def legacy_dir(self) -> Path:
        """Where candidate files were written before checkpoints moved into the database."""
        return self.data_dir / "checkpoints"

    def prepare(self) -> None:
        """Before the first job, what a retrain's gate would otherwise wait for: the gate's
        rivers (a river's raster takes a few hundred ms to bake) and the active checkpoint's
        flights on its ICs (the gate keeps them by sha256). Nothing here is needed: a
        failure is logged."""
        settings = self.gate
        factory = self._factory(settings.preset)
        specs = tuple(gate_specs(settings))
        for river in sorted({spec.river_seed for spec in specs}):
            factory(river)
        try:
            with self.sessions() as session:
                active = active_checkpoint(session)
                if active is None:
                    return
                net = self._reference_net(session, active)
                sha256 = active.sha256
        except (SQLAlchemyError, CheckpointFileError, OSError) as exc:
            log.warning("gate warm-up skipped: %s", exc)
            return
        reference_flights(factory, net, sha256, specs, settings, self._active_evals)

    def _reference_net(self, session: Session, row: Checkpoint) -> RiverNet:
        """The net of a checkpoint the gate compares against, loaded once per worker."""
        if row.sha256 not in self._nets:
            self._nets[row.sha256] = self._load(session, row).net
        return self._nets[row.sha256]

    def _factory(self, preset: str) -> EnvFactory:
        return self._env_factories.setdefault(preset, make_env_factory(preset))

    def run(self, job_id: int, *, cancelled: Any = None) -> JobOutcome:
        """Run the job; ``cancelled`` (a ``threading.Event``) is checked at every epoch."""
        with self.sessions() as session:
            job = get_job(session, job_id)
            progress = _Progress(session, job_id, cancelled)
            try:
                checkpoint_id = self._run(session, job, progress)
            except JobCancelledError:
                status = get_job(session, job_id).status
                return JobOutcome.CANCELLED if status is JobStatus.CANCELLED else JobOutcome.LOST
            except (
                JobRefusedError,
                TooFewInterventionsError,
                RetrainDivergedError,
                EmptyBufferError,
                UnknownMethodError,
                RetrainConfigError,
                CheckpointError,
                CheckpointFileError,
                StorageError,
            ) as exc:
                return self._fail(session, job_id, f"{_kind(exc)}{exc}")
            except Exception as exc:  # a bug must fail the job, not kill the worker
                log.exception("job %s crashed", job_id)
                return self._fail(session, job_id, f"internal error: {type(exc).__name__}: {exc}")
            try:
                succeed_job(session, job_id, result_checkpoint_id=checkpoint_id, worker=self.worker)
            except StorageError:
                status = get_job(session, job_id).status
                return JobOutcome.CANCELLED if status is JobStatus.CANCELLED else JobOutcome.LOST
            return JobOutcome.SUCCEEDED

    def _fail(self, session: Session, job_id: int, reason: str) -> JobOutcome:
        session.rollback()
        try:
            fail_job(session, job_id, error=reason, worker=self.worker)
        except StorageError:
            return JobOutcome.LOST
        log.info("job %s failed: %s", job_id, reason)
        return JobOutcome.FAILED

    def _run(self, session: Session, job: RetrainJob, progress: _Progress) -> int:
        config = job.config or {}
        spec = resolve_retrain_spec(job.method, config.get("retrain", {}))
        parent_row = self._parent(session, job)
        earlier = self._earlier_attempt(session, job)
        if earlier is not None:  # a retry: the candidate of a killed attempt, reused
            row, losses = earlier
            progress.stage("reused", STORED, parent_id=parent_row.id, candidate_id=row.id)
        else:
            row, losses = self._train(session, job, spec, parent_row, progress)
        progress.stage("gate", STORED, candidate_id=row.id)
        if row.gate_report is None:
            report = self._gate(session, row, losses, progress).to_dict()
            set_gate_report(session, row.id, report)
        else:  # the killed attempt gated it already: the verdict stands
            report = row.gate_report
        progress.stage(
            "gated",
            GATED,
            gate_passed=report["passed"],
            gate_decisive=bool(report.get("decisive")),
            gate_failures=report["failures"],
        )
        if config.get("auto_promote") and report["passed"]:
            self._auto_promote(session, job, row, report, progress)
        return row.id

    def _train(
        self,
        session: Session,
        job: RetrainJob,
        spec: RetrainSpec,
        parent_row: Checkpoint,
        progress: _Progress,
    ) -> tuple[Checkpoint, list[float]]:
        """Dataset -> the intervention floor -> retrain -> candidate (in the store) -> registry."""
        parent = self._load(session, parent_row)
        progress.stage("dataset", LOADED, parent_id=parent_row.id, method=spec.method.value)
        buffer = build_buffer(session, job.sortie_ids)
        minimum = self.min_interventions
        n = check_enough_interventions(buffer, minimum, job.sortie_ids)
        progress.stage("retrain", LOADED, interventions=n, min_interventions=minimum)
        candidate, stats = retrain(
            parent, buffer, spec.method, spec.config, on_epoch=progress.epoch
        )
        # A retrain with nothing to learn (e.g. no preference pair for SPAR-P) says so.
        progress.stage("retrained", TRAINED, noop_reason=stats.noop_reason)
        data, sha = checkpoint_bytes(candidate.net, candidate.meta)
        row = register_candidate(  # the bytes are committed with the row: no file anywhere
            session,
            method=spec.method.value,
            config={
                "retrain": spec.config.to_dict(),
                "net": candidate.net.cfg.to_dict(),
                "job_id": job.id,
                "data": candidate.meta.data,
            },
            sha256=sha,
            data=data,
            metrics=stats.to_dict(),
            parent_id=parent_row.id,
            trained_on=job.sortie_ids,
            actor_id=job.requested_by_id,
        )
        return row, list(stats.loss_per_epoch)

    def _earlier_attempt(
        self, session: Session, job: RetrainJob
    ) -> tuple[Checkpoint, list[float]] | None:
        """The candidate an earlier attempt of this job registered, if it can be reused.

        A worker killed after registering (e.g. during the gate) leaves the row behind; the
        retry gates (or has gated) that one instead of registering a second. One that no
        longer loads (its bytes corrupted) is discarded, and the job retrains.
        """
        reusable: tuple[Checkpoint, list[float]] | None = None
        for row in job_candidates(session, job.id):
            settled = row.gate_report is not None or row.promoted_at is not None
            losses = (row.metrics or {}).get("loss_per_epoch")
            if reusable is None and isinstance(losses, list):
                if not settled:
                    try:
                        load_registered(session, row, self.data_dir)
                    except CheckpointFileError as exc:
                        self._discard(session, row, f"retry of job {job.id}: {exc}")
                        continue
                reusable = (row, [float(v) for v in losses])
            elif not settled:
                self._discard(session, row, f"retry of job {job.id}: a duplicate candidate")
        return reusable

    def _discard(self, session: Session, row: Checkpoint, reason: str) -> None:
        path = legacy_file(row.path, self.data_dir) if row.path else None
        discard_candidate(session, row.id, reason=reason)  # its bytes go with it
        if path is not None and path.parent.resolve() == self.legacy_dir.resolve():
            path.unlink(missing_ok=True)  # a pre-0008 file a job of the workers wrote
        log.warning("checkpoint %s discarded: %s", row.id, reason)

    def _auto_promote(
        self,
        session: Session,
        job: RetrainJob,
        row: Checkpoint,
        report: dict[str, Any],
        progress: _Progress,
    ) -> None:
        """Promote a passed online candidate, unless its job asked for decisive evidence
        (the sortie's last promotion was recent) and the gate had none. Idempotent: a retry
        after the promotion committed promotes nothing more."""
        row = reload_checkpoint(session, row)
        if row.status is CheckpointStatus.ACTIVE or row.promoted_at is not None:
            progress.stage("promoted", GATED, promoted=True)
            return
        if (job.config or {}).get("promote_only_if_decisive") and not report.get("decisive"):
            progress.stage(
                "held",
                GATED,
                promoted=False,
                held_reason=(
                    "passed, but not decisively better, and this sortie's last promotion was"
                    " too recent: kept as a candidate"
                ),
            )
            return
        progress.check()  # a cancelled online job promotes nothing
        promote(session, row.id, actor_id=job.requested_by_id)
        progress.stage("promoted", GATED, promoted=True)

    def _parent(self, session: Session, job: RetrainJob) -> Checkpoint:
        if job.base_checkpoint_id is not None:
            return get_checkpoint(session, job.base_checkpoint_id)
        active = active_checkpoint(session)
        if active is None:
            raise JobRefusedError("the job names no parent and no checkpoint is active")
        return active

    def _load(self, session: Session, row: Checkpoint) -> LoadedCheckpoint:
        """A registered checkpoint from the store, refused unless it hashes to the registry's."""
        return load_registered(session, row, self.data_dir)

    def _candidate_bytes(self, session: Session, row: Checkpoint) -> bytes:
        """The candidate's bytes as stored, for the gate: its hash check judges them, so a
        corrupted candidate fails the gate with the reason in its report."""
        data = stored_bytes(session, row.id)
        return data if data is not None else registered_bytes(session, row, self.data_dir)

    def _gate(
        self, session: Session, candidate: Checkpoint, losses: list[float], progress: _Progress
    ) -> GateReport:
        settings = self.gate
        active_row = active_checkpoint(session)
        reference = (
            active_row
            if active_row is not None
            else get_checkpoint(session, candidate.parent_id or candidate.id)
        )
        reference_net = self._reference_net(session, reference)
        lineage_sorties = {
            s for c in lineage(session, candidate.id) for s in trained_on(session, c.id)
        }
        shadow_ids = recent_sorties(
            session, exclude=sorted(lineage_sorties), limit=settings.shadow_sorties
        )
        shadow = build_shadow_episodes(session, shadow_ids) if shadow_ids else None
        factory = self._factory(settings.preset)
        started = time.perf_counter()
        report = run_gate(
            candidate_path=self._candidate_bytes(session, candidate),
            candidate_sha256=candidate.sha256,
            loss_per_epoch=losses,
            active=reference_net,
            active_sha256=reference.sha256,
            env_factory=factory,
            settings=settings,
            exclude_rivers=sortie_river_seeds(session, sorted(lineage_sorties)),
            shadow=shadow,
            cache=self._active_evals,
            on_look=progress.gate_look,
        )
        report.settings["reference_checkpoint_id"] = reference.id
        report.settings["seconds"] = time.perf_counter() - started
        return report


def _kind(exc: Exception) -> str:
    if isinstance(exc, RetrainDivergedError):
        return "retrain diverged: "
    if isinstance(exc, CheckpointError | CheckpointFileError):
        return "checkpoint refused: "
    return ""


class _Progress:
    """Writes stage and per-epoch figures into the job, and stops a cancelled one."""

    def __init__(self, session: Session, job_id: int, cancelled: Any) -> None:
        self.session, self.job_id, self.cancelled = session, job_id, cancelled
        self.detail: dict[str, Any] = {"stage": "claimed", "epochs": [], "stage_s": {}}
        self.fraction = 0.0
        self.t0 = time.monotonic()

    def stage(self, name: str, fraction: float, **facts: Any) -> None:
        # Seconds since the run began at which each stage started: where a job's time goes.
        stage_s = {**self.detail["stage_s"], name: round(time.monotonic() - self.t0, 4)}
        self.detail = {**self.detail, "stage": name, "stage_s": stage_s, **facts}
        self.fraction = fraction
        self._write()

    def epoch(self, report: EpochReport) -> None:
        record = report.to_dict()
        self.detail = {
            **self.detail,
            **{k: record[k] for k in ("epoch", "loss", "kl", "gate_acceptance")},
            "of": report.epochs,
            "epochs": [*self.detail["epochs"], record][-MAX_EPOCH_RECORDS:],
        }
        self.fraction = LOADED + (TRAINED - LOADED) * report.epoch / report.epochs
        self._write()

    def gate_look(self, look: int, episodes: int) -> None:
        """The gate finished a look: shown in the job; a cancelled job stops here."""
        self.detail = {**self.detail, "gate_look": look, "gate_episodes": episodes}
        self._write()

    def check(self) -> None:
        if self.cancelled is not None and self.cancelled.is_set():
            raise JobCancelledError(f"job {self.job_id} is no longer this worker's")
        if get_job(self.session, self.job_id).status is not JobStatus.RUNNING:
            raise JobCancelledError(f"job {self.job_id} was cancelled")

    def _write(self) -> None:
        status = report_progress(self.session, self.job_id, self.fraction, detail=self.detail)
        if status is not JobStatus.RUNNING:
            raise JobCancelledError(f"job {self.job_id} is {status}")
        if self.cancelled is not None and self.cancelled.is_set():
            raise JobCancelledError(f"job {self.job_id} is no longer this worker's")
