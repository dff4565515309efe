"""One retrain job, start to end: dataset -> retrain -> candidate file -> registry -> gate.

The job's rows are read and written through ``storage`` only, the learning through
``core`` only; this module sequences them and turns every refusal into a failed job
with its reason (the worker never crashes on a bad job). Progress goes into the job as
it happens: the stage, and per epoch the losses, the KL and the FOCOPS gate acceptance.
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
from core.learn.job_spec import resolve_retrain_spec
from core.learn.methods import UnknownMethodError
from core.learn.retrain import retrain
from core.learn.rollout import EnvFactory, make_env_factory
from core.learn.validation_gate import (
    FAST_GATE,
    FULL_GATE,
    ActiveEvalCache,
    GateReport,
    GateSettings,
    evaluate_on_specs,
    gate_specs,
    run_gate,
)
from core.model import RiverNet
from core.model.checkpoint import Checkpoint as LoadedCheckpoint
from core.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from storage.checkpoints import (
    active_checkpoint,
    get_checkpoint,
    lineage,
    promote,
    register_candidate,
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
from storage.models import Checkpoint, JobStatus, RetrainJob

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
    fast_gate: GateSettings = FAST_GATE
    _env_factories: dict[str, EnvFactory] = field(default_factory=dict)
    _active_evals: ActiveEvalCache = field(default_factory=dict)
    _nets: dict[str, RiverNet] = field(default_factory=dict)

    @property
    def checkpoint_dir(self) -> Path:
        """Where candidate files are written."""
        return self.data_dir / "checkpoints"

    def prepare(self) -> None:
        """Before the first job, what an online retrain would otherwise wait for: the fast
        gate's rivers (a river's raster takes a few hundred ms to bake) and the active
        checkpoint's flights on its ICs (the gate keeps them by sha256). The full gate's
        rivers are built by its first job. Nothing here is needed: a failure is logged."""
        settings = self.fast_gate
        factory = self._factory(settings.preset)
        specs = tuple(gate_specs(settings))
        for river in sorted({spec.river_seed for spec in specs}):
            factory(river)
        try:
            with self.sessions() as session:
                active = active_checkpoint(session)
                if active is None:
                    return
                net = self._reference_net(active)
                sha256 = active.sha256
        except (SQLAlchemyError, CheckpointError, JobRefusedError, OSError) as exc:
            log.warning("gate warm-up skipped: %s", exc)
            return
        key = (sha256, specs)
        if key not in self._active_evals:
            self._active_evals[key] = evaluate_on_specs(
                factory, net, specs, settings.eval_seed, "active"
            )

    def _reference_net(self, row: Checkpoint) -> RiverNet:
        """The net of a checkpoint the gate compares against, loaded once per worker."""
        if row.sha256 not in self._nets:
            self._nets[row.sha256] = self._load(row).net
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
                RetrainDivergedError,
                EmptyBufferError,
                UnknownMethodError,
                RetrainConfigError,
                CheckpointError,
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
        parent = self._load(parent_row)
        progress.stage("dataset", LOADED, parent_id=parent_row.id, method=spec.method.value)
        buffer = build_buffer(session, job.sortie_ids)
        progress.stage("retrain", LOADED)
        candidate, stats = retrain(
            parent, buffer, spec.method, spec.config, on_epoch=progress.epoch
        )
        # A retrain with nothing to learn (e.g. no intervention for SPAR-HA) says so.
        progress.stage("retrained", TRAINED, noop_reason=stats.noop_reason)
        path = self.checkpoint_dir / f"job-{job.id}-attempt-{job.attempts}.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        sha = save_checkpoint(path, candidate.net, candidate.meta)
        row = register_candidate(
            session,
            method=spec.method.value,
            config={
                "retrain": spec.config.to_dict(),
                "net": candidate.net.cfg.to_dict(),
                "job_id": job.id,
                "data": candidate.meta.data,
            },
            sha256=sha,
            path=str(path.resolve()),
            metrics=stats.to_dict(),
            parent_id=parent_row.id,
            trained_on=job.sortie_ids,
            actor_id=job.requested_by_id,
        )
        progress.stage("gate", STORED, candidate_id=row.id)
        fast = config.get("gate") == "fast"
        report = self._gate(session, row, stats.loss_per_epoch, fast=fast)
        set_gate_report(session, row.id, report.to_dict())
        progress.stage("gated", GATED, gate_passed=report.passed, gate_failures=report.failures)
        if config.get("auto_promote") and report.passed:
            progress.check()  # a cancelled online job promotes nothing
            promote(session, row.id, actor_id=job.requested_by_id)
            progress.stage("promoted", GATED, promoted=True)
        return row.id

    def _parent(self, session: Session, job: RetrainJob) -> Checkpoint:
        if job.base_checkpoint_id is not None:
            return get_checkpoint(session, job.base_checkpoint_id)
        active = active_checkpoint(session)
        if active is None:
            raise JobRefusedError("the job names no parent and no checkpoint is active")
        return active

    def _load(self, row: Checkpoint) -> LoadedCheckpoint:
        """The file of a registered checkpoint, refused unless it hashes to the registry's."""
        net, meta = load_checkpoint(resolve_path(row.path, self.data_dir))
        if meta.sha256 != row.sha256:
            raise JobRefusedError(
                f"checkpoint {row.id}: file {row.path} hashes to {meta.sha256},"
                f" the registry holds {row.sha256}"
            )
        return LoadedCheckpoint(net, meta)

    def _gate(
        self, session: Session, candidate: Checkpoint, losses: list[float], *, fast: bool
    ) -> GateReport:
        settings = self.fast_gate if fast else self.gate
        active_row = active_checkpoint(session)
        reference = (
            active_row
            if active_row is not None
            else get_checkpoint(session, candidate.parent_id or candidate.id)
        )
        reference_net = self._reference_net(reference)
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
            candidate_path=resolve_path(candidate.path, self.data_dir),
            candidate_sha256=candidate.sha256,
            loss_per_epoch=losses,
            active=reference_net,
            active_sha256=reference.sha256,
            env_factory=factory,
            settings=settings,
            exclude_rivers=sortie_river_seeds(session, sorted(lineage_sorties)),
            shadow=shadow,
            cache=self._active_evals,
        )
        report.settings["reference_checkpoint_id"] = reference.id
        report.settings["seconds"] = time.perf_counter() - started
        return report


def resolve_path(stored: str, data_dir: Path) -> Path:
    """A registry path: absolute as is; relative ones inside the data directory if there,
    else relative to the working directory (how the shipped novice is registered)."""
    path = Path(stored)
    if path.is_absolute() or not (data_dir / path).exists():
        return path
    return data_dir / path


def _kind(exc: Exception) -> str:
    if isinstance(exc, RetrainDivergedError):
        return "retrain diverged: "
    if isinstance(exc, CheckpointError):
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
