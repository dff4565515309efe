"""FastAPI dependencies: the store session, the current user, role checks (template style),
and the parts of the server's state a route needs (the hot-swap's checkpoint watcher)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy.orm import Session

from server.security import (
    CSRF_HEADER,
    SESSION_COOKIE,
    UNSAFE_METHODS,
    bearer_token,
    csrf_matches,
)
from server.state import AppState
from server.swap import ActiveCheckpointWatcher
from storage.errors import AuthError
from storage.models import Role
from storage.users import hash_token, user_for_token


@dataclass(frozen=True)
class Principal:
    """Who is calling: the user behind a live token."""

    user_id: int
    username: str
    role: Role
    token: str
    via_cookie: bool

    @property
    def token_sha(self) -> str:
        return hash_token(self.token)


def get_state(request: Request) -> AppState:
    state: AppState = request.app.state.spar
    return state


StateDep = Annotated[AppState, Depends(get_state)]


def get_checkpoint_watcher(state: StateDep) -> ActiveCheckpointWatcher:
    return state.checkpoint_watcher


CheckpointWatcherDep = Annotated[ActiveCheckpointWatcher, Depends(get_checkpoint_watcher)]


def get_session(state: StateDep) -> Iterator[Session]:
    with state.store.sessions() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]


def authenticate_token(session: Session, token: str | None, *, via_cookie: bool) -> Principal:
    """The principal of ``token`` or a 401 (missing, unknown, revoked, expired, disabled)."""
    if not token:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "not logged in: send a bearer token or log in",
            headers={"WWW-Authenticate": "Bearer"},
        )
    try:
        user = user_for_token(session, token)
    except AuthError as exc:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, str(exc), headers={"WWW-Authenticate": "Bearer"}
        ) from exc
    return Principal(user.id, user.username, user.role, token, via_cookie)


def current_principal(request: Request, session: SessionDep) -> Principal:
    """Bearer header first, else the session cookie (which then needs the CSRF header)."""
    token = bearer_token(request.headers.get("authorization"))
    via_cookie = token is None
    if via_cookie:
        token = request.cookies.get(SESSION_COOKIE)
    principal = authenticate_token(session, token, via_cookie=via_cookie)
    unsafe = via_cookie and request.method in UNSAFE_METHODS
    if unsafe and not csrf_matches(principal.token, request.headers.get(CSRF_HEADER)):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            f"missing or wrong {CSRF_HEADER} header (cross-site request refused)",
        )
    return principal


CurrentUser = Annotated[Principal, Depends(current_principal)]


ROLES_ATTRIBUTE = "spar_required_roles"


def require_roles(*roles: Role) -> Callable[[Principal], Principal]:
    """A dependency admitting only ``roles`` (403 for the others)."""
    allowed = frozenset(roles)
    names = ", ".join(sorted(str(r) for r in allowed))

    def check(principal: CurrentUser) -> Principal:
        if principal.role not in allowed:
            raise HTTPException(
                status.HTTP_403_FORBIDDEN, f"this needs the role {names}; you are {principal.role}"
            )
        return principal

    # The OpenAPI document declares a 403 for each route behind such a check.
    setattr(check, ROLES_ATTRIBUTE, allowed)
    return check


def required_roles(dependency: Callable[..., object]) -> frozenset[Role]:
    """The roles a ``require_roles`` dependency admits (empty for any other callable)."""
    roles: frozenset[Role] = getattr(dependency, ROLES_ATTRIBUTE, frozenset())
    return roles


AnyRole = CurrentUser
Flier = Annotated[Principal, Depends(require_roles(Role.OVERSEER, Role.ADMIN))]
Labeller = Annotated[Principal, Depends(require_roles(Role.ANNOTATOR, Role.ADMIN))]
Admin = Annotated[Principal, Depends(require_roles(Role.ADMIN))]
