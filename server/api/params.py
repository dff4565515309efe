"""The integer types of the API's ids, offsets and step indices: each bounded to what the
store can hold, so a number past it is a 422 naming the field, never a driver error.

SQLite's INTEGER and PostgreSQL's BIGINT are signed 64-bit: a Python int past 2**63 - 1
bound into a query makes sqlite3 raise ``OverflowError`` (a 500 before these bounds).
Every integer a route takes from a path, a query or a body uses one of these types, and
``tests/server/test_api_contract.py`` fails for one that does not (it reads the OpenAPI
document: every integer there has a minimum and a maximum within the store's range).
Body fields are strict too: ``"3"``, ``3.0`` or ``true`` for an id is refused, not guessed.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import Field, StrictInt

SQL_INT_MAX = 2**63 - 1  # the largest value a 64-bit signed column holds
SQL_INT_MIN = -(2**63)

# A row id in a path (``/sorties/{sortie_id}``); the path is text, so it is parsed.
IdPath = Annotated[int, Path(ge=1, le=SQL_INT_MAX)]
# A step index in a path (``/sorties/{sortie_id}/steps/{t}``).
StepPath = Annotated[int, Path(ge=0, le=SQL_INT_MAX)]
# A row id in a query string (``?checkpoint_id=``): a filter, so optional.
OptionalIdQuery = Annotated[int | None, Query(ge=1, le=SQL_INT_MAX)]
# How many rows a page skips (``?offset=``).
OffsetQuery = Annotated[int, Query(ge=0, le=SQL_INT_MAX)]

# In a JSON body: a row id, a step index (``t``).
RowId = Annotated[StrictInt, Field(ge=1, le=SQL_INT_MAX)]
StepIndex = Annotated[StrictInt, Field(ge=0, le=SQL_INT_MAX)]


# FastAPI's OpenAPI model holds a schema's bounds as floats, and 2**63 - 1 as a float is
# 2**63: the document would allow one more than the store holds. Put the integers back.
_EXACT_BOUNDS = {float(SQL_INT_MAX): SQL_INT_MAX, float(SQL_INT_MIN): SQL_INT_MIN}


def exact_integer_bounds(node: object) -> None:
    """Make the ``minimum`` / ``maximum`` of every integer schema in ``node`` (an OpenAPI
    document, in place) integers again, the 64-bit limits exactly."""
    if isinstance(node, dict):
        if node.get("type") == "integer":
            for key in ("minimum", "maximum"):
                value = node.get(key)
                if isinstance(value, float) and value.is_integer():
                    node[key] = _EXACT_BOUNDS.get(value, int(value))
        for child in node.values():
            exact_integer_bounds(child)
    elif isinstance(node, list):
        for child in node:
            exact_integer_bounds(child)
