"""Annotators' revisions of a step's decision: appended, numbered, never overwritten.

A revision is the complete decision as the annotator now sees it (a^h, m, f, exclusion);
the latest revision wins. The recorded step itself is never modified, so the original
stays readable as revision 0. The executed action a^e is not revisable: it is what the
vehicle did, and the observations that follow came from it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from enum import Enum

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.actions import Action
from storage.codec import check_finite, decode_optional_action, encode_optional_action
from storage.errors import AuthError, InvalidRecordError, MissingStepError, NotFoundError
from storage.models import Relabel, Role, Step, User
from storage.models.base import utcnow

RELABEL_ROLES = frozenset({Role.ANNOTATOR, Role.ADMIN})
_MAX_REVISION_RACES = 5


class _Keep(Enum):
    KEEP = "keep"


KEEP = _Keep.KEEP  # "leave this part of the decision as it currently stands"


@dataclass(frozen=True)
class Decision:
    """The preference content of a step: what a relabel may change."""

    human_action: Action | None
    intervened: bool
    label: float
    excluded: bool


@dataclass(frozen=True)
class Revision:
    """One entry of a step's decision history; revision 0 is the step as recorded."""

    revision: int
    decision: Decision
    author_id: int | None
    created_at: datetime
    reason: str | None


def recorded_decision(step: Step) -> Decision:
    """The decision as taken live."""
    return Decision(
        human_action=decode_optional_action(step.human_action),
        intervened=step.intervened,
        label=step.label,
        excluded=step.excluded,
    )


def relabel_decision(relabel: Relabel) -> Decision:
    """The decision carried by one revision."""
    return Decision(
        human_action=decode_optional_action(relabel.human_action),
        intervened=relabel.intervened,
        label=relabel.label,
        excluded=relabel.excluded,
    )


def relabel_step(
    session: Session,
    *,
    step_id: int,
    author_id: int,
    reason: str,
    human_action: Action | Sequence[int] | _Keep | None = KEEP,
    intervened: bool | _Keep = KEEP,
    label: float | _Keep = KEEP,
    excluded: bool | _Keep = KEEP,
) -> Relabel:
    """Append a revision of a step's decision; parts not given keep their current value."""
    step = session.get(Step, step_id)
    if step is None:
        raise MissingStepError(f"step {step_id} does not exist; nothing was relabelled")
    author = session.get(User, author_id)
    if author is None:
        raise NotFoundError(f"user {author_id} does not exist")
    if author.role not in RELABEL_ROLES or author.disabled:
        raise AuthError(f"user {author.username!r} ({author.role}) may not relabel steps")
    if not reason or not reason.strip():
        raise InvalidRecordError("a relabel needs a reason")
    current = effective_decision(session, step)
    new_human = current.human_action if human_action is KEEP else human_action
    new_intervened = current.intervened if intervened is KEEP else bool(intervened)
    new_label = current.label if label is KEEP else check_finite(label, "label")
    row = {
        "step_id": step_id,
        "author_id": author_id,
        "reason": reason.strip(),
        "human_action": encode_optional_action(new_human, "human action"),
        "intervened": new_intervened,
        "label": new_label,
        "excluded": current.excluded if excluded is KEEP else bool(excluded),
    }
    if new_intervened and row["human_action"] is None:
        raise InvalidRecordError("an intervened decision needs the human action")
    # Two annotators may race for the same revision number; the unique key decides.
    for _ in range(_MAX_REVISION_RACES):
        last = session.scalar(select(func.max(Relabel.revision)).where(Relabel.step_id == step_id))
        relabel = Relabel(revision=(last or 0) + 1, created_at=utcnow(), **row)
        session.add(relabel)
        try:
            session.commit()
        except IntegrityError:
            session.rollback()
            continue
        return relabel
    raise InvalidRecordError(f"step {step_id} is being relabelled concurrently; try again")


def latest_relabels(
    session: Session,
    *,
    step_ids: Sequence[int] | None = None,
    sortie_ids: Sequence[int] | None = None,
) -> dict[int, Relabel]:
    """The winning revision of each relabelled step, by step id: of the steps ``step_ids``
    or of every step of the sorties ``sortie_ids`` (exactly one of the two). A step never
    relabelled has no entry."""
    if (step_ids is None) == (sortie_ids is None):
        raise TypeError("latest_relabels takes step_ids or sortie_ids, one of the two")
    newest = select(Relabel.step_id, func.max(Relabel.revision).label("revision"))
    if step_ids is not None:
        if not step_ids:
            return {}
        newest = newest.where(Relabel.step_id.in_(step_ids))
    else:
        # By sortie in the query itself: a whole sortie's step ids could be more bound
        # parameters than a driver takes in one statement.
        newest = newest.join(Step, Step.id == Relabel.step_id).where(
            Step.sortie_id.in_(list(sortie_ids or ()))
        )
    winners = newest.group_by(Relabel.step_id).subquery()
    stmt = select(Relabel).join(
        winners,
        (Relabel.step_id == winners.c.step_id) & (Relabel.revision == winners.c.revision),
    )
    return {r.step_id: r for r in session.scalars(stmt)}


def latest_relabel(session: Session, step_id: int) -> Relabel | None:
    """The winning revision of a step, if any."""
    return latest_relabels(session, step_ids=[step_id]).get(step_id)


def effective_decision(session: Session, step: Step) -> Decision:
    """The decision that counts: the latest revision, or the recorded one."""
    latest = latest_relabel(session, step.id)
    return relabel_decision(latest) if latest is not None else recorded_decision(step)


def decision_history(session: Session, step_id: int) -> list[Revision]:
    """Revision 0 (as recorded) followed by every relabel in order."""
    step = session.get(Step, step_id)
    if step is None:
        raise MissingStepError(f"step {step_id} does not exist")
    history = [Revision(0, recorded_decision(step), step.decided_by_id, step.recorded_at, None)]
    stmt = select(Relabel).where(Relabel.step_id == step_id).order_by(Relabel.revision)
    for r in session.scalars(stmt):
        history.append(
            Revision(r.revision, relabel_decision(r), r.author_id, r.created_at, r.reason)
        )
    return history
