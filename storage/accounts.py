"""Account administration for the console: listing users and tokens, roles, disabling.

Credentials themselves (hashing, login, issuing and checking tokens) are in
``storage.users``; this module is what the admin page changes.
"""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from storage.audit import record_audit
from storage.errors import AuthError, NotFoundError
from storage.models import ApiToken, Role, User
from storage.models.base import utcnow


def list_users(session: Session) -> Sequence[User]:
    """Every user, oldest first."""
    return session.scalars(select(User).order_by(User.id)).all()


def get_user(session: Session, user_id: int) -> User:
    """The user, or ``NotFoundError``."""
    user = session.get(User, user_id)
    if user is None:
        raise NotFoundError(f"user {user_id} does not exist")
    return user


def user_by_name(session: Session, username: str) -> User:
    """The user called ``username``, or ``NotFoundError``."""
    user = session.scalar(select(User).where(User.username == username))
    if user is None:
        raise NotFoundError(f"user {username!r} does not exist")
    return user


def count_admins(session: Session) -> int:
    """Enabled admins: the last one may not be demoted or disabled."""
    rows = session.scalars(select(User).where(User.role == Role.ADMIN, User.disabled.is_(False)))
    return len(rows.all())


def set_role(session: Session, *, user_id: int, role: Role | str, actor_id: int | None) -> User:
    """Change a user's role (audited); the last enabled admin keeps theirs."""
    user = get_user(session, user_id)
    new = Role(role)
    last_admin = user.role == Role.ADMIN and not user.disabled and count_admins(session) <= 1
    if new != Role.ADMIN and last_admin:
        raise AuthError("the last enabled admin cannot lose the admin role")
    old = user.role
    user.role = new
    record_audit(
        session,
        action="user.role",
        actor_id=actor_id,
        target=f"user:{user_id}",
        detail={"from": str(old), "to": str(new)},
        commit=False,
    )
    session.commit()
    return user


def set_disabled(session: Session, *, user_id: int, disabled: bool, actor_id: int | None) -> User:
    """Disable (or re-enable) a user; disabling revokes their tokens at once (audited)."""
    user = get_user(session, user_id)
    if disabled and user.role == Role.ADMIN and not user.disabled and count_admins(session) <= 1:
        raise AuthError("the last enabled admin cannot be disabled")
    user.disabled = bool(disabled)
    if disabled:
        session.execute(
            update(ApiToken)
            .where(ApiToken.user_id == user_id, ApiToken.revoked_at.is_(None))
            .values(revoked_at=utcnow())
        )
    record_audit(
        session,
        action="user.disable" if disabled else "user.enable",
        actor_id=actor_id,
        target=f"user:{user_id}",
        commit=False,
    )
    session.commit()
    return user


def list_tokens(session: Session, *, user_id: int) -> Sequence[ApiToken]:
    """A user's tokens (revoked ones too, for the record), newest first."""
    get_user(session, user_id)
    stmt = select(ApiToken).where(ApiToken.user_id == user_id).order_by(ApiToken.id.desc())
    return session.scalars(stmt).all()


def get_token(session: Session, token_id: int) -> ApiToken:
    """The token row, or ``NotFoundError``."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"API token {token_id} does not exist")
    return row
