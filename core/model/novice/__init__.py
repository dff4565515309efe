"""The shipped novice: the pretrained policy every HITL experiment starts from.

``novice.pt`` was written by ``spar pretrain`` (PPO on training rivers, see
``core.learn.pretrain``); ``novice.json`` beside it (``core.learn.novice_manifest``)
records the command, seed, wall time, the checkpoint's sha256 and its metrics beside a
random policy and the scripted overseer.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from core.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint

NOVICE_FILE = "novice.pt"
MANIFEST_FILE = "novice.json"


def novice_path() -> Path:
    """Path of the shipped novice checkpoint."""
    return Path(__file__).resolve().parent / NOVICE_FILE


def manifest_path() -> Path:
    """Path of the shipped novice's manifest."""
    return Path(__file__).resolve().parent / MANIFEST_FILE


def load_manifest() -> dict[str, Any]:
    """The novice's manifest as a dict; ``CheckpointError`` if it is missing or unreadable."""
    path = manifest_path()
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"cannot read the novice manifest {path}: {e}") from e
    if not isinstance(record, dict):
        raise CheckpointError(f"the novice manifest {path} is not a JSON object")
    return record


def load_novice() -> Checkpoint:
    """Load the shipped novice (its sealed sha256 is verified by ``load_checkpoint``)."""
    return load_checkpoint(novice_path())
