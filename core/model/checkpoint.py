"""Checkpoint files: weights + the full config + lineage, sealed by a sha256.

Layout: a magic line ``SPAR-CKPT 1``, a line with the sha256 hex of the payload, then
the payload (a ``torch.save`` of ``{"arch", "config", "meta", "state_dict"}``; config
and meta as JSON strings so ``weights_only`` loading suffices and nothing is executed).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import torch

from core.model.config import ConfigError, RiverNetConfig
from core.model.river_net import RiverNet

MAGIC = b"SPAR-CKPT 1\n"
ARCH = "RiverNet"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be trusted or does not fit; the message says why."""


@dataclass(frozen=True)
class CheckpointMeta:
    """What a checkpoint is: how it was trained, from what, on which data.

    ``sha256`` is the hash of the file it was loaded from (None before the first save);
    ``parent_sha256`` the hash of the checkpoint it was retrained from.
    """

    method: str = "init"
    hyperparams: dict[str, Any] = field(default_factory=dict)
    parent_sha256: str | None = None
    data: dict[str, Any] = field(default_factory=dict)  # n_episodes, n_steps, ... fingerprint
    metrics: dict[str, Any] = field(default_factory=dict)
    created_at: str = field(default_factory=lambda: datetime.now(UTC).isoformat())
    sha256: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (without ``sha256``, which the file carries outside the payload)."""
        d = asdict(self)
        d.pop("sha256")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], sha256: str | None = None) -> CheckpointMeta:
        """Rebuild from ``to_dict``; unknown fields are an error."""
        names = {f.name for f in fields(cls)} - {"sha256"}
        unknown = set(d) - names
        if unknown:
            raise CheckpointError(f"checkpoint meta has unknown fields {sorted(unknown)}")
        return cls(**d, sha256=sha256)


class Checkpoint(NamedTuple):
    """A loaded (or freshly retrained) checkpoint: ``net, meta = checkpoint``."""

    net: RiverNet
    meta: CheckpointMeta


# What ``load_checkpoint`` reads: a file's path, or a checkpoint's bytes (a database blob).
CheckpointSource = str | Path | bytes


def checkpoint_bytes(net: RiverNet, meta: CheckpointMeta) -> tuple[bytes, str]:
    """``net`` and ``meta`` as a checkpoint's bytes (what a file holds) and their sha256."""
    payload = {
        "arch": ARCH,
        "config": json.dumps(net.cfg.to_dict(), sort_keys=True),
        "meta": json.dumps(meta.to_dict(), sort_keys=True, default=_json_default),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    digest = hashlib.sha256(body).hexdigest()
    return MAGIC + digest.encode() + b"\n" + body, digest


def save_checkpoint(path: str | Path, net: RiverNet, meta: CheckpointMeta) -> str:
    """Write ``net`` and ``meta`` to ``path`` atomically; return the file's sha256."""
    data, digest = checkpoint_bytes(net, meta)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)  # readers never see a half-written checkpoint
    return digest


def load_checkpoint(
    source: CheckpointSource, expected_config: RiverNetConfig | None = None
) -> Checkpoint:
    """Load and verify a checkpoint (a file, or its bytes); raise ``CheckpointError`` saying
    why it is refused.

    Refused: not a SPAR checkpoint, a hash mismatch (tampered or truncated), another
    architecture, a config record that does not rebuild, weights that do not fit the
    config, or a config different from ``expected_config`` when given.
    """
    if isinstance(source, bytes):
        raw, path = source, f"checkpoint bytes ({len(source)} B)"
    else:
        path = str(source)
        try:
            raw = Path(source).read_bytes()
        except OSError as e:
            raise CheckpointError(f"cannot read checkpoint {path}: {e}") from e
    if not raw.startswith(MAGIC):
        raise CheckpointError(f"{path} is not a SPAR checkpoint (no {MAGIC!r} header)")
    head, sep, body = raw[len(MAGIC) :].partition(b"\n")
    stored = head.decode(errors="replace")
    if not sep or len(stored) != 64:
        raise CheckpointError(f"{path}: malformed sha256 line")
    actual = hashlib.sha256(body).hexdigest()
    if actual != stored:
        raise CheckpointError(
            f"{path}: sha256 mismatch (file says {stored[:12]}..., content is {actual[:12]}...);"
            " the file was modified or truncated"
        )
    try:
        payload = torch.load(io.BytesIO(body), map_location="cpu", weights_only=True)
        arch = payload["arch"]
        cfg_record = json.loads(payload["config"])
        meta_record = json.loads(payload["meta"])
        state = payload["state_dict"]
    except Exception as e:  # any decoding failure of a hash-valid file is a format error
        raise CheckpointError(f"{path}: unreadable payload ({type(e).__name__}: {e})") from e
    if arch != ARCH:
        raise CheckpointError(f"{path}: architecture {arch!r}, expected {ARCH!r}")
    try:
        cfg = RiverNetConfig.from_dict(cfg_record)
    except (ConfigError, TypeError) as e:
        raise CheckpointError(f"{path}: config does not match RiverNetConfig: {e}") from e
    if expected_config is not None and cfg != expected_config:
        diff = config_diff(expected_config, cfg)
        raise CheckpointError(f"{path}: config differs from the expected one: {diff}")
    net = RiverNet(cfg)
    mismatch = _state_mismatch(net, state)
    if mismatch:
        raise CheckpointError(f"{path}: weights do not fit the recorded config: {mismatch}")
    net.load_state_dict(state)
    return Checkpoint(net, CheckpointMeta.from_dict(meta_record, sha256=actual))


def config_diff(a: RiverNetConfig, b: RiverNetConfig) -> str:
    """'field: a -> b' for every differing config field (switches compared whole)."""
    da, db = a.to_dict(), b.to_dict()
    return ", ".join(f"{k}: {da[k]} -> {db[k]}" for k in da if da[k] != db[k]) or "none"


def _state_mismatch(net: RiverNet, state: Any) -> str:
    if not isinstance(state, dict):
        return f"state_dict is a {type(state).__name__}"
    own = net.state_dict()
    missing, unknown = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    if missing or unknown:
        return f"missing {missing}, unexpected {unknown}"
    bad = [
        f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}"
        for k, v in own.items()
        if not isinstance(state[k], torch.Tensor) or state[k].shape != v.shape
    ]
    return "; ".join(bad)


def _json_default(o: object) -> object:
    if hasattr(o, "item"):
        return o.item()  # numpy / torch scalars in hyperparams or metrics
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
