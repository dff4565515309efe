"""Where the paper benchmark's results live, and how a run reads a record it did not write."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

PAPER_RESULTS = Path(__file__).resolve().parents[2] / "bench" / "results" / "paper"


def read_record(out: Path, name: str) -> dict[str, Any] | None:
    """The JSON record ``name`` in ``out``, else the committed one (``PAPER_RESULTS``),
    else None: a report rendered into another directory (``--from-raw``, ``--out``) still
    finds the choices made on the reserved seeds (sweep.json, product_sweep.json)."""
    for path in (out / name, PAPER_RESULTS / name):
        if path.is_file():
            record: dict[str, Any] = json.loads(path.read_text())
            return record
    return None
