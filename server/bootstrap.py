"""First start and every start: the store migrated, an admin, an active checkpoint.

Run by the app's lifespan before it serves anything. Nothing here happens at import.
"""

from __future__ import annotations

import logging
import secrets
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from core.model.checkpoint import load_checkpoint
from core.model.novice import novice_path
from server.settings import ServerSettings
from storage.accounts import has_users
from storage.checkpoints import has_checkpoints, promote, register_candidate
from storage.db import make_engine, make_sessionmaker
from storage.frames import FrameStore
from storage.migrate import current_revision, head_revision, upgrade
from storage.models import Role
from storage.server_leases import reap_orphaned_sorties
from storage.users import create_user

log = logging.getLogger("spar.serve")

ADMIN_USERNAME = "admin"


@dataclass
class Store:
    """The open store of a running server."""

    engine: Engine
    sessions: sessionmaker[Session]
    frames: FrameStore
    data_dir: Path
    first_admin_password: str | None  # set on first start only, printed once
    closed_orphans: list[int]


def open_store(settings: ServerSettings, server_id: str = "spar-serve") -> Store:
    """Migrate (new database: create; older revision: upgrade, said in the log), then
    make sure an admin and an active checkpoint exist, and end the sorties no server flies
    any more (``server_id`` is this server, named in their notes)."""
    store = settings.store()
    store.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(store.database_url, sqlite_synchronous=store.sqlite_synchronous)
    where = engine.url.render_as_string(hide_password=True)
    current, head = current_revision(engine), head_revision()
    if current is None:
        log.info("creating the store at %s (schema %s)", where, head)
        upgrade(engine, data_dir=store.data_dir)
    elif current != head:
        log.warning("upgrading the store at %s from schema %s to %s", where, current, head)
        upgrade(engine, data_dir=store.data_dir)
    sessions = make_sessionmaker(engine)
    frames = FrameStore(store.frames_dir)
    with sessions() as session:
        password = _ensure_admin(session, settings)
        _ensure_active_checkpoint(session)
        # Sorties without an owner (from before ownership) and those whose owner's lease ran
        # out; a dead server's sorties whose lease still runs are ended by the heartbeat
        # (server.ownership) once it has: another live server may still be flying them.
        orphans = reap_orphaned_sorties(session, by_server=server_id, grace_s=0.0)
    if orphans:
        log.warning("ended %d sortie(s) no server flies any more: %s", len(orphans), orphans)
    return Store(engine, sessions, frames, store.data_dir, password, orphans)


def _ensure_admin(session: Session, settings: ServerSettings) -> str | None:
    if has_users(session):
        return None
    given = settings.admin_password.get_secret_value() if settings.admin_password else None
    password = given or secrets.token_urlsafe(12)
    create_user(session, username=ADMIN_USERNAME, role=Role.ADMIN, password=password)
    return None if given else password


def _ensure_active_checkpoint(session: Session) -> None:
    """On a store with no checkpoint at all, the shipped novice becomes the active one.

    Its bytes go into the database with its row, so the store stays self-contained.
    """
    if has_checkpoints(session):
        return
    data = novice_path().read_bytes()
    net, meta = load_checkpoint(data)  # verified before it is registered
    assert meta.sha256 is not None
    checkpoint = register_candidate(
        session,
        method=meta.method,
        config={"net": net.cfg.to_dict(), "meta": meta.to_dict()},
        sha256=meta.sha256,
        data=data,
        metrics=dict(meta.metrics),
    )
    promote(session, checkpoint.id)
    log.info("registered the shipped novice as checkpoint %d (active)", checkpoint.id)
