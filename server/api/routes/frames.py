"""Stored frames by their content address."""

from __future__ import annotations

import re

from fastapi import APIRouter, HTTPException, Response, status

from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, StateDep
from storage.errors import NotFoundError, StorageError

router = APIRouter(prefix="/frames", tags=["frames"], route_class=StrictJSONRoute)

_ADDRESS = re.compile(r"[0-9a-f]{64}")


@router.get("/{sha256}", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def get_frame(sha256: str, principal: AnyRole, state: StateDep) -> Response:
    """The PNG at this address (cached for ever: the address is its content)."""
    if not _ADDRESS.fullmatch(sha256):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, "a frame address is 64 hex digits"
        )
    try:
        png = state.store.frames.get_png(sha256)
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc
    except StorageError as exc:
        raise HTTPException(
            status.HTTP_500_INTERNAL_SERVER_ERROR, f"frame {sha256} is unreadable: {exc}"
        ) from exc
    return Response(
        png,
        media_type="image/png",
        headers={"Cache-Control": "private, max-age=31536000, immutable"},
    )
