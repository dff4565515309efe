"""Login, logout, who am I. Failed logins are rate-limited and audited."""

from __future__ import annotations

from datetime import timedelta

from fastapi import APIRouter, HTTPException, Request, Response, status

from server.api.presenters import user_public
from server.api.schemas import LoginIn, LoginOut, UserPublic
from server.api.strict_json import StrictJSONRoute
from server.api.ws import close_connections
from server.deps import CurrentUser, SessionDep, StateDep
from server.login_limits import RetryLaterError
from server.security import CSRF_COOKIE, SESSION_COOKIE, csrf_for
from storage.accounts import token_by_hash
from storage.audit import record_audit
from storage.errors import AuthError
from storage.users import authenticate, get_user, issue_token, revoke_token, user_for_token

router = APIRouter(prefix="/auth", tags=["auth"], route_class=StrictJSONRoute)


@router.post(
    "/login",
    response_model=LoginOut,
    responses={
        401: {"description": "Wrong username or password (the same for an unknown user)"},
        429: {
            "description": "Too many failed logins for this name or address",
            "headers": {
                "Retry-After": {
                    "description": "Seconds until a login is tried again",
                    "schema": {"type": "integer"},
                    "required": True,
                }
            },
        },
    },
)
def login(
    body: LoginIn, request: Request, response: Response, session: SessionDep, state: StateDep
) -> LoginOut:
    """Exchange a username and password for a session token (also set as a cookie)."""
    # The TCP peer, or what a trusted proxy says it is (SPAR_TRUSTED_PROXIES), never a
    # header the client wrote itself.
    client = request.client.host if request.client else "unknown"
    try:
        state.limiter.check(body.username, client)
    except RetryLaterError as exc:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"too many failed logins for this name or from this address; try again in"
            f" {exc.seconds} s",
            headers={"Retry-After": str(exc.seconds)},
        ) from exc
    try:
        user = authenticate(session, username=body.username, password=body.password)
    except AuthError as exc:
        state.limiter.failed(body.username, client)
        record_audit(
            session, action="auth.login_failed", detail={"username": body.username, "from": client}
        )
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, str(exc)) from exc
    state.limiter.succeeded(body.username, client)
    lifetime = timedelta(hours=state.settings.session_hours)
    issued = issue_token(session, user_id=user.id, name="console session", expires_in=lifetime)
    record_audit(session, action="auth.login", actor_id=user.id, detail={"from": client})
    token_row = user_for_token(session, issued.token)  # proves the new token works
    assert token_row.id == user.id
    csrf = csrf_for(issued.token)
    max_age = int(state.settings.session_hours * 3600)
    secure = state.settings.cookie_secure
    response.set_cookie(
        SESSION_COOKIE,
        issued.token,
        max_age=max_age,
        httponly=True,
        samesite="strict",
        secure=secure,
        path="/",
    )
    response.set_cookie(
        CSRF_COOKIE,
        csrf,
        max_age=max_age,
        httponly=False,
        samesite="strict",
        secure=secure,
        path="/",
    )
    return LoginOut(
        token=issued.token,
        expires_at=issued.expires_at,
        csrf_token=csrf,
        user=user_public(user),
    )


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(
    principal: CurrentUser, response: Response, session: SessionDep, state: StateDep
) -> Response:
    """Revoke the token in use; its open WebSockets close at once."""
    row = token_by_hash(session, principal.token_sha)
    if row is not None:
        revoke_token(session, token_id=row.id, actor_id=principal.user_id)
    close_connections(state, [principal.token_sha], "logged out")
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserPublic)
def me(principal: CurrentUser, session: SessionDep) -> UserPublic:
    """The logged-in user."""
    return user_public(get_user(session, principal.user_id))
