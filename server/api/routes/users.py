"""Users and API tokens (admin only); every change is audited."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response, status

from server.api.params import IdPath
from server.api.presenters import audit_public, token_public, user_public
from server.api.schemas import (
    AuditPublic,
    TokenCreate,
    TokenIssued,
    TokenPublic,
    UserCreate,
    UserPublic,
    UserUpdate,
)
from server.api.strict_json import StrictJSONRoute
from server.api.ws import WS_ROLES, close_connections
from server.connections import CLOSE_FORBIDDEN
from server.deps import Admin, SessionDep, StateDep
from storage.accounts import change_role, get_token, set_disabled, usernames
from storage.audit import list_audit, record_audit
from storage.errors import AuthError, NotFoundError
from storage.users import (
    create_user,
    get_user,
    issue_token,
    list_tokens,
    list_users,
    revoke_token,
    set_password,
)

router = APIRouter(tags=["users"], route_class=StrictJSONRoute)


def _not_found(exc: NotFoundError) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, str(exc))


@router.get("/users", response_model=list[UserPublic])
def users(principal: Admin, session: SessionDep) -> list[UserPublic]:
    """Every user."""
    return [user_public(u) for u in list_users(session)]


@router.post(
    "/users",
    response_model=UserPublic,
    status_code=status.HTTP_201_CREATED,
    responses={409: {"description": "The username is taken (usernames ignore case)"}},
)
def add_user(body: UserCreate, principal: Admin, session: SessionDep) -> UserPublic:
    """Create a user."""
    try:
        user = create_user(session, username=body.username, role=body.role, password=body.password)
    except AuthError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    record_audit(
        session,
        action="user.create",
        actor_id=principal.user_id,
        target=f"user:{user.id}",
        detail={"role": body.role},
    )
    return user_public(user)


@router.patch(
    "/users/{user_id}",
    response_model=UserPublic,
    responses={409: {"description": "The last enabled admin would be demoted or disabled"}},
)
def update_user(
    user_id: IdPath, body: UserUpdate, principal: Admin, session: SessionDep, state: StateDep
) -> UserPublic:
    """Change a role, disable or enable, or set a new password."""
    try:
        if body.role is not None:
            change_role(session, user_id=user_id, role=body.role, actor_id=principal.user_id)
            if body.role not in WS_ROLES:  # the user's open sockets may no longer watch
                tokens = [t.token_sha256 for t in list_tokens(session, user_id=user_id)]
                close_connections(
                    state, tokens, f"your role is now {body.role}", code=CLOSE_FORBIDDEN
                )
        if body.disabled is not None:
            tokens = [t.token_sha256 for t in list_tokens(session, user_id=user_id)]
            set_disabled(
                session, user_id=user_id, disabled=body.disabled, actor_id=principal.user_id
            )
            if body.disabled:
                close_connections(state, tokens, "account disabled")
        if body.password is not None:
            set_password(session, user_id=user_id, password=body.password)
            record_audit(
                session,
                action="user.password",
                actor_id=principal.user_id,
                target=f"user:{user_id}",
            )
        user = get_user(session, user_id)
    except NotFoundError as exc:
        raise _not_found(exc) from exc
    except AuthError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    return user_public(user)


@router.get("/users/{user_id}/tokens", response_model=list[TokenPublic])
def tokens(user_id: IdPath, principal: Admin, session: SessionDep) -> list[TokenPublic]:
    """A user's tokens, revoked ones included."""
    try:
        return [token_public(t) for t in list_tokens(session, user_id=user_id)]
    except NotFoundError as exc:
        raise _not_found(exc) from exc


@router.post(
    "/users/{user_id}/tokens",
    response_model=TokenIssued,
    status_code=status.HTTP_201_CREATED,
    responses={409: {"description": "The user is disabled"}},
)
def new_token(
    user_id: IdPath, body: TokenCreate, principal: Admin, session: SessionDep
) -> TokenIssued:
    """Issue an API token for scripts; the token is shown only in this answer."""
    try:
        user = get_user(session, user_id)
        if user.disabled:
            raise HTTPException(status.HTTP_409_CONFLICT, f"{user.username} is disabled")
        issued = issue_token(session, user_id=user_id, name=body.name)
    except NotFoundError as exc:
        raise _not_found(exc) from exc
    except AuthError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    record_audit(
        session,
        action="token.issue",
        actor_id=principal.user_id,
        target=f"token:{issued.token_id}",
        detail={"user": user.username, "name": body.name},
    )
    return TokenIssued(id=issued.token_id, token=issued.token, expires_at=issued.expires_at)


@router.delete("/tokens/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke(token_id: IdPath, principal: Admin, session: SessionDep, state: StateDep) -> Response:
    """Revoke a token; it stops working at once, open WebSockets included."""
    try:
        row = get_token(session, token_id)
        revoke_token(session, token_id=token_id)
    except NotFoundError as exc:
        raise _not_found(exc) from exc
    close_connections(state, [row.token_sha256], "token revoked")
    record_audit(
        session, action="token.revoke", actor_id=principal.user_id, target=f"token:{token_id}"
    )
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/audit", response_model=list[AuditPublic])
def audit(
    principal: Admin, session: SessionDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[AuditPublic]:
    """The most recent audit events."""
    names = usernames(session)
    return [audit_public(e, names) for e in list_audit(session, limit=limit)]
