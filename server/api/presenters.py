"""Presenters: a stored row or a live object in, the API's response body out.

Every ``*_public`` body the routes and the WebSocket send is built here, from what the
caller already read (the store's rows through ``storage``, the live sortie's state): a
presenter reads nothing itself, so a route is parse, call, present.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from server.api.retrain_schemas import (
    CheckpointDetail,
    CheckpointRatePublic,
    InterventionRatesPublic,
    JobPublic,
    OnlinePublic,
    RatePublic,
    SortieRatePublic,
)
from server.api.schemas import (
    AuditPublic,
    CheckpointPublic,
    EffectiveDecision,
    PosePublic,
    RevisionPublic,
    SegmenterParamsOut,
    SortiePublic,
    StepPublic,
    StepQueryPublic,
    TokenPublic,
    UserPublic,
)
from server.online import OnlineRetrainer
from server.segmenter_settings import FIELDS, SegmenterSettings
from server.sorties.run import SortieRun
from storage.codec import decode_action, decode_optional_action
from storage.intervention_stats import REVIEWED_SOURCES, InterventionRates, RateCount
from storage.models import ApiToken, AuditEvent, Checkpoint, Relabel, RetrainJob, Step, User
from storage.relabels import Revision, recorded_decision, relabel_decision
from storage.sortie_queries import SortieSummary


# ------------------------------------------------------------------ users, tokens, audit
def user_public(user: User) -> UserPublic:
    return UserPublic(
        id=user.id,
        username=user.username,
        role=str(user.role),
        disabled=bool(user.disabled),
        created_at=user.created_at,
    )


def token_public(t: ApiToken) -> TokenPublic:
    return TokenPublic(
        id=t.id,
        name=t.name,
        created_at=t.created_at,
        revoked_at=t.revoked_at,
        expires_at=t.expires_at,
        last_used_at=t.last_used_at,
    )


def audit_public(e: AuditEvent, names: dict[int, str]) -> AuditPublic:
    """One audit event, its actor named (``names``: ``storage.accounts.usernames``)."""
    return AuditPublic(
        id=e.id,
        actor=names.get(e.actor_id) if e.actor_id else None,
        action=e.action,
        target=e.target,
        detail=e.detail or {},
        created_at=e.created_at,
    )


# ------------------------------------------------------------------------------ sorties
def sortie_public(
    summary: SortieSummary, run: SortieRun | None, *, live_servers: frozenset[str] = frozenset()
) -> SortiePublic:
    """A sortie as stored, with the live run's counts and state while it flies here; one
    that another live server flies (its owner in ``live_servers``) is ``remote``: its live
    routes and WebSocket answer here too, relayed to the owner (``server.owner_proxy``)."""
    s = summary.sortie
    remote = run is None and s.ended_at is None and s.owner_server_id in live_servers
    config = s.config or {}
    steps = run.stats.steps if run is not None and run.live else summary.steps
    interventions = (
        run.stats.interventions if run is not None and run.live else summary.interventions
    )
    reward = run.stats.episode_reward if run is not None and run.live else summary.reward
    state = (
        str(run.state)
        if run is not None
        else "ended"
        if s.ended_at
        else "remote"
        if remote
        else "orphaned"
    )
    return SortiePublic(
        id=s.id,
        state=state,
        mode=config.get("mode"),
        vehicle=summary.vehicle,
        preset=config.get("preset"),
        river_seed=config.get("river_seed"),
        ic_seed=s.ic_seed,
        site=config.get("site"),
        checkpoint_id=run.loop.policy.checkpoint_id if run is not None else s.start_checkpoint_id,
        controller=run.controller[1] if run is not None and run.controller else None,
        t=run.loop.t if run is not None else summary.steps,
        steps=steps,
        interventions=interventions,
        intervention_rate=interventions / steps if steps else 0.0,
        episode_reward=reward,
        started_at=s.started_at,
        ended_at=s.ended_at,
        end_reason=str(s.end_reason)
        if s.end_reason
        else (str(run.end_reason) if run is not None and run.end_reason else None),
        stop_reason=s.notes if s.ended_at else (run.stop_reason if run is not None else None),
        live=bool(run is not None and run.live) or remote,
        owner_server=s.owner_server_id if s.ended_at is None else None,
        segmenter=config.get("segmenter"),
        queries=config.get("queries"),
        labels=run.planner.counts() if run is not None and run.planner is not None else None,
    )


def step_public(
    step: Step, latest: Relabel | None, names: dict[int, str], history: list[RevisionPublic] | None
) -> StepPublic:
    """A recorded step with its effective decision (``latest``, its winning relabel, if
    any) and, for one step alone, its decision ``history``."""
    eff = relabel_decision(latest) if latest is not None else recorded_decision(step)
    human = decode_optional_action(step.human_action)
    pose = (
        PosePublic(x=step.x_m, y=step.y_m, z=step.z_m, yaw=step.yaw_rad)
        if step.x_m is not None
        and step.y_m is not None
        and step.z_m is not None
        and step.yaw_rad is not None
        else None
    )
    probs = step.branch_probs
    return StepPublic(
        id=step.id,
        t=step.t,
        agent_action=list(decode_action(step.agent_action)),
        human_action=list(human) if human else None,
        executed_action=list(decode_action(step.executed_action)),
        intervened=step.intervened,
        label=step.label,
        excluded=step.excluded,
        branch_probs=[probs[i : i + 3] for i in range(0, len(probs), 3)] if probs else None,
        agent_logp=step.agent_logp,
        estimated_reward=step.estimated_reward,
        true_reward=step.true_reward,
        checkpoint_id=step.checkpoint_id,
        decision_source=str(step.decision_source) if step.decision_source else None,
        decided_by=names.get(step.decided_by_id) if step.decided_by_id else None,
        decision_latency_ms=step.decision_latency_ms,
        pose=pose,
        rgb_frame=step.rgb_frame,
        mask_frame=step.mask_frame,
        done=step.done,
        end_reason=str(step.end_reason) if step.end_reason else None,
        recorded_at=step.recorded_at,
        query=StepQueryPublic(
            rule=step.query_rule,
            score=step.query_score,
            probability=step.query_probability,
            answer=step.query_answer or "",
            latency_ms=step.query_latency_ms,
        )
        if step.query_rule is not None
        else None,
        effective=EffectiveDecision(
            human_action=list(eff.human_action) if eff.human_action else None,
            intervened=eff.intervened,
            label=eff.label,
            excluded=eff.excluded,
            revision=latest.revision if latest is not None else 0,
        ),
        history=history,
    )


def revisions_public(history: Sequence[Revision], names: dict[int, str]) -> list[RevisionPublic]:
    """A step's decision history (``storage.relabels.decision_history``: revision 0 as
    recorded, then the relabels), each author named."""
    return [
        RevisionPublic(
            revision=r.revision,
            author=names.get(r.author_id) if r.author_id else None,
            created_at=r.created_at,
            reason=r.reason,
            human_action=list(r.decision.human_action) if r.decision.human_action else None,
            intervened=r.decision.intervened,
            label=r.decision.label,
            excluded=r.decision.excluded,
        )
        for r in history
    ]


# -------------------------------------------------------------------------- checkpoints
def checkpoint_public(c: Checkpoint) -> CheckpointPublic:
    return CheckpointPublic(
        id=c.id,
        parent_id=c.parent_id,
        method=c.method,
        status=str(c.status),
        sha256=c.sha256,
        created_at=c.created_at,
        promoted_at=c.promoted_at,
        metrics=c.metrics or {},
        gate_passed=bool(c.gate_report["passed"]) if c.gate_report is not None else None,
    )


def checkpoint_detail(
    c: Checkpoint, lineage: Iterable[Checkpoint], trained_on: Iterable[int]
) -> CheckpointDetail:
    """A checkpoint with its config and gate report, the chain of its parents (root
    first, ending with ``c``) and the sorties it was trained on."""
    return CheckpointDetail(
        **checkpoint_public(c).model_dump(),
        config=c.config or {},
        gate_report=c.gate_report,
        lineage=[x.id for x in lineage],
        trained_on=list(trained_on),
    )


# --------------------------------------------------------------------------- retraining
def job_public(j: RetrainJob) -> JobPublic:
    return JobPublic(
        id=j.id,
        status=str(j.status),
        method=j.method,
        sortie_ids=list(j.sortie_ids),
        config=j.config or {},
        base_checkpoint_id=j.base_checkpoint_id,
        result_checkpoint_id=j.result_checkpoint_id,
        progress=j.progress,
        detail=j.detail,
        error=j.error,
        worker=j.worker,
        attempts=j.attempts,
        requested_by_id=j.requested_by_id,
        created_at=j.created_at,
        started_at=j.started_at,
        finished_at=j.finished_at,
    )


def online_public(
    sortie_id: int, retrainer: OnlineRetrainer | None, *, jobs: list[int] | None = None
) -> OnlinePublic:
    """A sortie's online mode: on with ``retrainer``, or off (None); ``jobs``, when given,
    are the jobs queued so far (those of the retrainer just turned off)."""
    if retrainer is None:
        return OnlinePublic(sortie_id=sortie_id, enabled=False, every=None, jobs=jobs or [])
    return OnlinePublic(
        sortie_id=sortie_id,
        enabled=True,
        every=retrainer.every,
        jobs=list(retrainer.jobs) if jobs is None else jobs,
    )


def _rate(c: RateCount) -> dict[str, Any]:
    return {
        "steps": c.steps,
        "reviewed_steps": c.reviewed_steps,
        "interventions": c.interventions,
        "rate": c.rate,
    }


def intervention_rates_public(rates: InterventionRates) -> InterventionRatesPublic:
    """Intervention rates per sortie (each split by proposing checkpoint, those without a
    checkpoint last) and per checkpoint."""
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


# ---------------------------------------------------------------------------- segmenter
def segmenter_params_public(settings: SegmenterSettings) -> SegmenterParamsOut:
    """The segmenter's current values, where they come from, the environment's, and each
    field's range."""
    return SegmenterParamsOut(
        name="opencv-water",
        params=settings.get().as_dict(),
        source=settings.source,
        defaults=settings.environment.as_dict(),
        fields=FIELDS,
    )
