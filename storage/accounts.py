"""Account administration guards for the console, on top of ``storage.users``.

``storage.users`` holds credentials and the plain operations; this module adds what an
admin page needs besides: lookups by name, id and token hash, the user-name map, and the
rule that the last enabled admin can be neither demoted nor disabled (or nobody could
administer the console).
"""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.errors import AuthError, NotFoundError
from storage.models import ApiToken, Role, User
from storage.users import disable_user, enable_user, get_user, named, set_role


def user_by_name(session: Session, username: str) -> User:
    """The user called ``username`` (in any case), or ``NotFoundError``."""
    user = session.scalar(select(User).where(named(username)))
    if user is None:
        raise NotFoundError(f"user {username!r} does not exist")
    return user


def get_token(session: Session, token_id: int) -> ApiToken:
    """The token row, or ``NotFoundError``."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"API token {token_id} does not exist")
    return row


def token_by_hash(session: Session, token_sha256: str) -> ApiToken | None:
    """The token row whose secret hashes to ``token_sha256``, if any (revoked ones too)."""
    return session.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_sha256))


def usernames(session: Session) -> dict[int, str]:
    """Every user's name by id: how the API names authors, deciders and actors."""
    return {u.id: u.username for u in session.scalars(select(User))}


def has_users(session: Session) -> bool:
    """Whether any account exists (a new store has none until its first admin)."""
    return bool(session.scalar(select(func.count()).select_from(User)))


def _is_last_admin(session: Session, user: User) -> bool:
    if user.role != Role.ADMIN or user.disabled:
        return False
    admins = session.scalar(
        select(func.count())
        .select_from(User)
        .where(User.role == Role.ADMIN, User.disabled.is_(False))
    )
    return int(admins or 0) <= 1


def change_role(session: Session, *, user_id: int, role: Role | str, actor_id: int | None) -> User:
    """``storage.users.set_role``, refused for the last enabled admin."""
    user = get_user(session, user_id)
    if Role(role) != Role.ADMIN and _is_last_admin(session, user):
        raise AuthError("the last enabled admin cannot lose the admin role")
    return set_role(session, user_id=user_id, role=role, actor_id=actor_id)


def set_disabled(session: Session, *, user_id: int, disabled: bool, actor_id: int | None) -> User:
    """Disable (tokens revoked at once) or re-enable; the last enabled admin stays."""
    user = get_user(session, user_id)
    if not disabled:
        return enable_user(session, user_id=user_id, actor_id=actor_id)
    if _is_last_admin(session, user):
        raise AuthError("the last enabled admin cannot be disabled")
    return disable_user(session, user_id=user_id, actor_id=actor_id)
