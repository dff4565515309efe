"""Retraining over REST (admin only): start a job, follow its progress, cancel it."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status

from server.api.params import IdPath
from server.api.presenters import job_public
from server.api.retrain_schemas import JobPublic, RetrainCreate
from server.api.strict_json import StrictJSONRoute
from server.deps import Admin, SessionDep
from server.worker.requests import RetrainRequestError, queue_retrain
from storage.errors import JobTransitionError, NotFoundError
from storage.jobs import cancel_job, get_job, list_jobs
from storage.models import JobStatus

router = APIRouter(prefix="/jobs", tags=["retraining"], route_class=StrictJSONRoute)


@router.post("", response_model=JobPublic, status_code=status.HTTP_201_CREATED)
def start_retrain(body: RetrainCreate, principal: Admin, session: SessionDep) -> JobPublic:
    """Queue a retrain; 422 with the reason (and nothing queued) for a bad request."""
    try:
        job = queue_retrain(
            session,
            sortie_ids=body.sortie_ids,
            method=body.method,
            hyperparams=body.hyperparams,
            parent_id=body.parent_id,
            requested_by_id=principal.user_id,
        )
    except RetrainRequestError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    return job_public(job)


@router.get("", response_model=list[JobPublic])
def jobs(
    principal: Admin,
    session: SessionDep,
    status_: Annotated[JobStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> list[JobPublic]:
    """Most recent jobs first, optionally of one status."""
    return [job_public(j) for j in list_jobs(session, status=status_, limit=limit)]


@router.get("/{job_id}", response_model=JobPublic)
def job(job_id: IdPath, principal: Admin, session: SessionDep) -> JobPublic:
    """A job's status and progress (stage, epochs with losses, KL, gate acceptance)."""
    try:
        return job_public(get_job(session, job_id))
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc


@router.post(
    "/{job_id}/cancel",
    response_model=JobPublic,
    responses={409: {"description": "The job has finished"}},
)
def cancel(job_id: IdPath, principal: Admin, session: SessionDep) -> JobPublic:
    """Cancel a queued or running job (a running one stops at its next epoch); 409 if done."""
    try:
        return job_public(cancel_job(session, job_id))
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
    except JobTransitionError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
