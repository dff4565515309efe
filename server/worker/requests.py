"""Queueing a retrain the way the REST routes and online mode do: checked first, so a bad
request is refused with its reason and nothing is queued."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy.orm import Session

from core.learn.job_spec import resolve_retrain_spec
from core.learn.methods import UnknownMethodError
from core.learn.retrain_types import RetrainConfigError
from storage.errors import StorageError, UnknownSortieError
from storage.jobs import enqueue_retrain
from storage.models import RetrainJob
from storage.sorties import count_steps, get_sortie

ONLINE_PRIORITY = 10  # online retrains go before admins' batch retrains


class RetrainRequestError(ValueError):
    """A retrain request that cannot be queued; the message says why (a 422 over REST)."""


def queue_retrain(
    session: Session,
    *,
    sortie_ids: Sequence[int],
    method: str | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    parent_id: int | None = None,
    requested_by_id: int | None = None,
    auto_promote: bool = False,
    promote_only_if_decisive: bool = False,
    priority: int = 0,
) -> RetrainJob:
    """Check the request (method, hyperparameters, sorties with steps, parent) and queue it.

    The job records the resolved method and every hyperparameter, so it runs the same way
    whatever the defaults become. Every job runs the worker's full gate (and its floor of
    interventions); ``auto_promote`` promotes what the gate passed (only when decisively
    better with ``promote_only_if_decisive``). ``RetrainRequestError`` for anything wrong.
    """
    try:
        spec = resolve_retrain_spec(method, hyperparams)
    except (UnknownMethodError, RetrainConfigError) as exc:
        raise RetrainRequestError(str(exc)) from exc
    ids = [int(i) for i in sortie_ids]
    if len(set(ids)) != len(ids):
        raise RetrainRequestError(f"sortie ids must not repeat: {ids}")
    config = {
        "retrain": spec.config.to_dict(),
        "gate": "full",
        "auto_promote": bool(auto_promote),
        "promote_only_if_decisive": bool(promote_only_if_decisive),
    }
    if not ids:
        raise RetrainRequestError("a retrain needs at least one sortie")
    try:
        check_sorties_have_steps(session, ids)
        job = enqueue_retrain(
            session,
            method=spec.method.value,
            sortie_ids=ids,
            config=config,
            requested_by_id=requested_by_id,
            base_checkpoint_id=parent_id,
            priority=priority,
        )
    except StorageError as exc:  # unknown sorties or parent: nothing was queued
        session.rollback()
        raise RetrainRequestError(str(exc)) from exc
    return job


def check_sorties_have_steps(session: Session, sortie_ids: Sequence[int]) -> None:
    """Refuse unknown sorties, and sorties with no recorded step (nothing to learn from)."""
    missing = []
    for i in sortie_ids:
        try:
            get_sortie(session, i)
        except UnknownSortieError:
            missing.append(i)
    if missing:
        raise RetrainRequestError(f"sorties {missing} do not exist")
    empty = [i for i in sortie_ids if count_steps(session, i) == 0]
    if empty:
        raise RetrainRequestError(f"sorties {empty} have no recorded steps")
