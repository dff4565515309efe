"""Sorties a dead process left open, closed at a server's start."""

from __future__ import annotations

import contextlib

from sqlalchemy.orm import Session

from storage.errors import NotFoundError
from storage.recorder import SortieRecorder
from storage.sorties import open_sortie_ids


def close_orphaned_sorties(session: Session, recorder: SortieRecorder) -> list[int]:
    """Sorties left open by a process that died: closed with a note saying so."""
    ids = open_sortie_ids(session)
    for sortie_id in ids:
        with contextlib.suppress(NotFoundError):  # deleted meanwhile
            recorder.end_sortie(
                sortie_id,
                end_reason=None,
                notes="closed at server start: left open by a server that stopped"
                " without ending it",
            )
    return ids
