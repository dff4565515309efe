"""``spar users``: accounts from the terminal (add, list, passwd, revoke-token)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from sqlalchemy.orm import Session

from server.api.params import SQL_INT_MAX
from storage.accounts import get_token, user_by_name
from storage.audit import record_audit
from storage.db import make_sessionmaker
from storage.errors import AuthError, NotFoundError, StorageError
from storage.migrate import open_migrated_engine
from storage.models import Role
from storage.settings import StoreSettings
from storage.users import (
    MIN_PASSWORD_LENGTH,
    create_user,
    list_tokens,
    list_users,
    revoke_token,
    set_password,
)

users_app = typer.Typer(
    name="users", help="Console accounts and their API tokens.", no_args_is_help=True
)

DataDir = Annotated[
    Path | None,
    typer.Option("--data-dir", help="Data directory (default $SPAR_DATA_DIR or ./data)."),
]
Url = Annotated[
    str | None, typer.Option("--url", help="Database URL (default $SPAR_DATABASE_URL).")
]


@contextmanager
def _session(url: str | None, data_dir: Path | None) -> Iterator[Session]:
    settings = StoreSettings.from_env(data_dir=data_dir, database_url=url)
    try:
        engine = open_migrated_engine(settings.database_url)
    except StorageError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    try:
        with make_sessionmaker(engine)() as session:
            yield session
    finally:
        engine.dispose()


def _password(given: str | None) -> str:
    if given is not None:
        return given
    return str(typer.prompt("password", hide_input=True, confirmation_prompt=True))


@users_app.command("add")
def add(
    username: str,
    role: Annotated[str, typer.Option(help="overseer, annotator or admin.")] = "overseer",
    password: Annotated[str | None, typer.Option(help="Asked for when not given.")] = None,
    url: Url = None,
    data_dir: DataDir = None,
) -> None:
    """Create a user."""
    if role not in {r.value for r in Role}:
        typer.echo(f"error: role must be overseer, annotator or admin, got {role!r}", err=True)
        raise typer.Exit(2)
    secret = _password(password)
    if len(secret) < MIN_PASSWORD_LENGTH:
        typer.echo(f"error: a password needs at least {MIN_PASSWORD_LENGTH} characters", err=True)
        raise typer.Exit(2)
    with _session(url, data_dir) as session:
        try:
            user = create_user(session, username=username, role=role, password=secret)
        except AuthError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc
        record_audit(
            session,
            action="user.create",
            target=f"user:{user.id}",
            detail={"role": role, "via": "cli"},
        )
        typer.echo(f"created {role} {username!r} (id {user.id})")


@users_app.command("list")
def list_command(url: Url = None, data_dir: DataDir = None) -> None:
    """Users with their role, state and live tokens."""
    with _session(url, data_dir) as session:
        for user in list_users(session):
            live = [t for t in list_tokens(session, user_id=user.id) if t.revoked_at is None]
            state = "disabled" if user.disabled else "enabled"
            tokens = ", ".join(f"{t.id}:{t.name}" for t in live) or "-"
            typer.echo(
                f"{user.id:>4}  {user.username:<20} {user.role!s:<10} {state:<9} tokens {tokens}"
            )


@users_app.command("passwd")
def passwd(
    username: str,
    password: Annotated[str | None, typer.Option(help="Asked for when not given.")] = None,
    url: Url = None,
    data_dir: DataDir = None,
) -> None:
    """Set a user's password."""
    secret = _password(password)
    with _session(url, data_dir) as session:
        try:
            user = user_by_name(session, username)
            set_password(session, user_id=user.id, password=secret)
        except (NotFoundError, AuthError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc
        record_audit(
            session, action="user.password", target=f"user:{user.id}", detail={"via": "cli"}
        )
        typer.echo(f"password of {username!r} changed")


@users_app.command("revoke-token")
def revoke(
    token_id: Annotated[
        int, typer.Argument(min=1, max=SQL_INT_MAX, help="the token's id (64-bit, as stored)")
    ],
    url: Url = None,
    data_dir: DataDir = None,
) -> None:
    """Revoke an API token by id (see `spar users list`)."""
    with _session(url, data_dir) as session:
        try:
            get_token(session, token_id)
            revoke_token(session, token_id=token_id)
        except NotFoundError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc
        record_audit(
            session, action="token.revoke", target=f"token:{token_id}", detail={"via": "cli"}
        )
        typer.echo(f"token {token_id} revoked")
