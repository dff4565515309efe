"""Stored frames by their content address."""

from __future__ import annotations

import re

import httpx
from fastapi import APIRouter, HTTPException, Request, Response, status

from server.api.params import OptionalIdQuery
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, StateDep
from server.owner_proxy import FORWARDED_HEADER, RELAY_TIMEOUT_S
from storage.errors import NotFoundError, StorageError
from storage.server_leases import recording_server

router = APIRouter(prefix="/frames", tags=["frames"], route_class=StrictJSONRoute)

_ADDRESS = re.compile(r"[0-9a-f]{64}")


@router.get("/{sha256}", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def get_frame(
    sha256: str,
    principal: AnyRole,
    state: StateDep,
    request: Request,
    sortie: OptionalIdQuery = None,
) -> Response:
    """The PNG at this address (cached for ever: the address is its content). Frames stay
    on the disk of the server that recorded them: with ``sortie`` named, one that is not
    here is fetched from the server that flew that sortie (several servers on one store)."""
    if not _ADDRESS.fullmatch(sha256):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, "a frame address is 64 hex digits"
        )
    try:
        png = state.store.frames.get_png(sha256)
    except NotFoundError as exc:
        if sortie is None or FORWARDED_HEADER in request.headers:
            raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
        png = _from_recording_server(state, request, sortie, sha256, str(exc))
    except StorageError as exc:
        raise HTTPException(
            status.HTTP_500_INTERNAL_SERVER_ERROR, f"frame {sha256} is unreadable: {exc}"
        ) from exc
    return Response(
        png,
        media_type="image/png",
        headers={"Cache-Control": "private, max-age=31536000, immutable"},
    )


def _from_recording_server(
    state: StateDep, request: Request, sortie_id: int, sha256: str, missing: str
) -> bytes:
    """The frame from the server that recorded sortie ``sortie_id``; a 404 saying why not."""
    with state.store.sessions() as session:
        server = recording_server(session, sortie_id)
    if server is None or server.server_id == state.manager.server_id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, missing)
    if not server.alive:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"frame {sha256} is on server {server.server_id}, which is not running",
        )
    headers = {k: v for k, v in request.headers.items() if k in ("authorization", "cookie")}
    headers[FORWARDED_HEADER] = state.manager.server_id or "unknown"
    try:
        answer = httpx.get(
            f"{server.url}/api/frames/{sha256}", headers=headers, timeout=RELAY_TIMEOUT_S
        )
    except httpx.HTTPError as exc:
        raise HTTPException(
            status.HTTP_502_BAD_GATEWAY,
            f"frame {sha256} is on server {server.server_id}, which did not answer:"
            f" {type(exc).__name__}",
        ) from exc
    if answer.status_code != 200:
        raise HTTPException(answer.status_code, f"server {server.server_id}: {answer.text[:200]}")
    return answer.content
