"""Checkpoint round trip and the refusals: tampered, truncated, other architecture."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
import torch

from core.actions import ActionSwitches
from core.model import RiverNet, RiverNetConfig
from core.model.checkpoint import (
    MAGIC,
    CheckpointError,
    CheckpointMeta,
    load_checkpoint,
    save_checkpoint,
)


def _meta() -> CheckpointMeta:
    return CheckpointMeta(
        method="SPAR-H",
        hyperparams={"alpha": 1.0, "epochs": 10},
        parent_sha256="ab" * 32,
        data={"n_episodes": 5, "n_steps": 846, "n_interventions": 144},
    )


def test_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(1)
    cfg = RiverNetConfig(latent_dim=32, switches=ActionSwitches(first_branch_wins=False))
    net = RiverNet(cfg)
    sha = save_checkpoint(tmp_path / "a.ckpt", net, _meta())
    net2, meta = load_checkpoint(tmp_path / "a.ckpt")
    assert net2.cfg == cfg
    assert meta.sha256 == sha and meta.method == "SPAR-H"
    assert meta.hyperparams == {"alpha": 1.0, "epochs": 10}
    assert meta.data["n_interventions"] == 144 and meta.parent_sha256 == "ab" * 32
    for (k, v), (k2, v2) in zip(net.state_dict().items(), net2.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(v, v2)
    assert not list(tmp_path.glob("*.tmp"))


def test_tampered_file_refused(tmp_path: Path) -> None:
    p = tmp_path / "a.ckpt"
    save_checkpoint(p, RiverNet(), _meta())
    raw = bytearray(p.read_bytes())
    raw[-100] ^= 0xFF
    p.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="sha256 mismatch"):
        load_checkpoint(p)


def test_truncated_and_foreign_files_refused(tmp_path: Path) -> None:
    p = tmp_path / "a.ckpt"
    save_checkpoint(p, RiverNet(), _meta())
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(p)
    q = tmp_path / "b.pt"
    torch.save(RiverNet().state_dict(), q)
    with pytest.raises(CheckpointError, match="not a SPAR checkpoint"):
        load_checkpoint(q)
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.ckpt")


def _forge(path: Path, payload: dict) -> None:
    """A hash-valid file with a payload of our choosing (another program's checkpoint)."""
    import hashlib

    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    path.write_bytes(MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)


def test_other_architecture_refused(tmp_path: Path) -> None:
    net = RiverNet()
    base = {
        "arch": "RiverNet",
        "config": json.dumps(net.cfg.to_dict()),
        "meta": json.dumps(_meta().to_dict()),
        "state_dict": net.state_dict(),
    }
    p = tmp_path / "x.ckpt"
    _forge(p, {**base, "arch": "TransformerNet"})
    with pytest.raises(CheckpointError, match="architecture 'TransformerNet'"):
        load_checkpoint(p)
    # config says 64-d latent but the weights are 32-d: refused, naming the tensor
    small = RiverNet(RiverNetConfig(latent_dim=32)).state_dict()
    _forge(p, {**base, "state_dict": small})
    with pytest.raises(CheckpointError, match=r"do not fit.*encoder.weight_hh_l0"):
        load_checkpoint(p)
    cfg = net.cfg.to_dict() | {"n_layers": 2}
    _forge(p, {**base, "config": json.dumps(cfg)})
    with pytest.raises(CheckpointError, match="unknown \\['n_layers'\\]"):
        load_checkpoint(p)


def test_expected_config_mismatch_refused(tmp_path: Path) -> None:
    p = tmp_path / "a.ckpt"
    save_checkpoint(p, RiverNet(RiverNetConfig(latent_dim=32)), _meta())
    with pytest.raises(CheckpointError, match="latent_dim: 64 -> 32"):
        load_checkpoint(p, expected_config=RiverNetConfig())
    free = RiverNetConfig(latent_dim=32, switches=ActionSwitches(block_backward=False))
    with pytest.raises(CheckpointError, match="switches"):
        load_checkpoint(p, expected_config=free)
