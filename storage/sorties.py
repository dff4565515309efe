"""Reading sorties and their steps, and deleting sorties; a sortie that trained a
checkpoint cannot be deleted.

``delete_sortie`` is the only way steps and relabels leave the store: the database's
DELETE triggers refuse them otherwise (migration 0004).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

from sqlalchemy import ColumnElement, CursorResult, delete, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.audit import record_audit
from storage.errors import DeletionRefusedError, UnknownSortieError
from storage.models import (
    CheckpointSortie,
    FailsafeEvent,
    JobStatus,
    Relabel,
    RetrainJob,
    Sortie,
    SortieDeletionPermit,
    Step,
)


def get_sortie(session: Session, sortie_id: int) -> Sortie:
    """The sortie, or ``UnknownSortieError``."""
    sortie = session.get(Sortie, sortie_id)
    if sortie is None:
        raise UnknownSortieError(f"sortie {sortie_id} does not exist")
    return sortie


def list_sorties(session: Session, *, limit: int = 100, offset: int = 0) -> Sequence[Sortie]:
    """Most recent sorties first."""
    stmt = select(Sortie).order_by(Sortie.id.desc()).limit(limit).offset(offset)
    return session.scalars(stmt).all()


def sortie_steps(session: Session, sortie_id: int) -> Sequence[Step]:
    """A sortie's stored steps in time order (as recorded, relabels not applied)."""
    get_sortie(session, sortie_id)
    stmt = select(Step).where(Step.sortie_id == sortie_id).order_by(Step.t)
    return session.scalars(stmt).all()


def sortie_exists(session: Session, sortie_id: int) -> bool:
    """Whether the store holds this sortie."""
    return session.get(Sortie, sortie_id) is not None


def open_sortie_ids(session: Session) -> list[int]:
    """The sorties not ended (at a server's start: left open by a process that died)."""
    return list(session.scalars(select(Sortie.id).where(Sortie.ended_at.is_(None))))


STEP_QUERY_FILTERS = ("asked", "demonstrated", "skipped", "not_asked")


def step_page(
    session: Session,
    sortie_id: int,
    *,
    offset: int,
    limit: int,
    intervened: bool | None = None,
    query: str | None = None,
) -> tuple[list[Step], int]:
    """A page of a sortie's steps in time order (as recorded), and how many steps match in
    all; ``intervened`` keeps only the overridden steps (True) or only the others (False);
    ``query`` (``STEP_QUERY_FILTERS``) the steps asked as queries, answered, skipped, or
    never asked."""
    stmt = select(Step).where(Step.sortie_id == sortie_id)
    count = select(func.count(Step.id)).where(Step.sortie_id == sortie_id)
    conditions: list[ColumnElement[bool]] = []
    if intervened is not None:
        conditions.append(Step.intervened.is_(intervened))
    if query is not None:
        if query not in STEP_QUERY_FILTERS:
            raise ValueError(f"query filter is one of {', '.join(STEP_QUERY_FILTERS)}")
        conditions.append(
            Step.query_rule.is_not(None)
            if query == "asked"
            else Step.query_rule.is_(None)
            if query == "not_asked"
            else Step.query_answer == query
        )
    for condition in conditions:
        stmt, count = stmt.where(condition), count.where(condition)
    steps = list(session.scalars(stmt.order_by(Step.t).offset(offset).limit(limit)))
    return steps, int(session.scalar(count) or 0)


def step_at(session: Session, sortie_id: int, t: int) -> Step | None:
    """The sortie's step ``t``, if recorded."""
    return session.scalar(select(Step).where(Step.sortie_id == sortie_id, Step.t == t))


def count_steps(session: Session, sortie_id: int) -> int:
    """How many steps a sortie has."""
    stmt = select(func.count()).select_from(Step).where(Step.sortie_id == sortie_id)
    return int(session.scalar(stmt) or 0)


def delete_sortie(session: Session, sortie_id: int, *, actor_id: int | None = None) -> None:
    """Delete a sortie with its steps, relabels and failsafe events, unless it is in use.

    Refused (``DeletionRefusedError``) if a checkpoint was trained on it or a pending job
    will train on it. Frame files stay: they are content-addressed and may be shared.
    """
    get_sortie(session, sortie_id)
    trained = session.scalars(
        select(CheckpointSortie.checkpoint_id).where(CheckpointSortie.sortie_id == sortie_id)
    ).all()
    if trained:
        raise DeletionRefusedError(
            f"sortie {sortie_id} cannot be deleted: checkpoints {sorted(trained)} were trained"
            " on it (retire and delete those first, or keep the sortie)"
        )
    pending = [
        job.id
        for job in session.scalars(
            select(RetrainJob).where(RetrainJob.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]))
        )
        if sortie_id in job.sortie_ids
    ]
    if pending:
        raise DeletionRefusedError(
            f"sortie {sortie_id} cannot be deleted: retrain jobs {pending} are about to use it"
        )
    step_ids = select(Step.id).where(Step.sortie_id == sortie_id).scalar_subquery()
    try:
        # The permit is what the DELETE triggers on steps and relabels wait for (migration
        # 0004); it goes again before the commit, so no other connection ever sees it.
        session.execute(insert(SortieDeletionPermit).values(sortie_id=sortie_id))
        session.execute(delete(Relabel).where(Relabel.step_id.in_(step_ids)))
        session.execute(delete(Step).where(Step.sortie_id == sortie_id))
        session.execute(delete(FailsafeEvent).where(FailsafeEvent.sortie_id == sortie_id))
        # A DML statement's result is a CursorResult (the one with a rowcount).
        gone = cast(
            CursorResult[Any], session.execute(delete(Sortie).where(Sortie.id == sortie_id))
        )
        session.execute(
            delete(SortieDeletionPermit).where(SortieDeletionPermit.sortie_id == sortie_id)
        )
        if gone.rowcount != 1:
            raise UnknownSortieError(f"sortie {sortie_id} was deleted meanwhile")
        record_audit(
            session,
            action="sortie.delete",
            actor_id=actor_id,
            target=f"sortie:{sortie_id}",
            commit=False,
        )
        session.commit()
    except UnknownSortieError:
        session.rollback()
        raise
    except IntegrityError as exc:
        # A checkpoint linked the sortie between the check above and the delete: the
        # triggers or the foreign key refuse, and nothing of the sortie is lost.
        session.rollback()
        raise DeletionRefusedError(
            f"sortie {sortie_id} cannot be deleted: it became referenced ({exc.orig})"
        ) from exc
