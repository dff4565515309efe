"""Export a set of sorties to Parquet (a row per step, frames beside) and import it back.

Layout of an export directory::

    manifest.json      format version, counts
    sorties.parquet    a row per sortie (``sortie`` = its position in the export)
    steps.parquet      a row per step, as recorded; frames referenced by relative path
    relabels.parquet   every revision, authors by username
    frames/ab/<sha256>.png

Importing writes everything in one transaction: all of it or none of it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from sqlalchemy import Table, insert
from sqlalchemy.orm import Session

from core.actions import N_BRANCHES
from core.buffer import OBS_BITS
from core.end_reasons import EndReason
from storage.codec import (
    decode_action,
    decode_optional_action,
    encode_action,
    encode_optional_action,
    pack_obs,
    unpack_obs,
)
from storage.errors import DatasetError, InvalidRecordError
from storage.frames import FrameStore, is_frame_address, require_readable_png
from storage.models import Relabel, Sortie, Step
from storage.portable import EXPORT_FORMAT_VERSION, NameMaps, load_sorties, scenario_fields
from storage.recorder import GeoPosition, Pose, StepRecord, step_row

FRAMES_DIR = "frames"
_ACTION = pa.list_(pa.int8(), N_BRANCHES)

SORTIE_SCHEMA = pa.schema(
    [
        ("sortie", pa.int32()),
        ("vehicle", pa.string()),
        ("vehicle_kind", pa.string()),
        ("scenario", pa.string()),  # JSON of the scenario's fields, or null
        ("start_checkpoint_sha256", pa.string()),
        ("overseer", pa.string()),
        ("ic_seed", pa.int64()),
        ("config", pa.string()),  # JSON
        ("started_at", pa.timestamp("us", tz="UTC")),
        ("ended_at", pa.timestamp("us", tz="UTC")),
        ("end_reason", pa.string()),
        ("final_obs", pa.list_(pa.uint8(), OBS_BITS)),
        ("notes", pa.string()),
    ]
)

STEP_SCHEMA = pa.schema(
    [
        ("sortie", pa.int32()),
        ("t", pa.int32()),
        ("obs", pa.list_(pa.uint8(), OBS_BITS)),
        ("rgb_path", pa.string()),
        ("mask_path", pa.string()),
        *((name, pa.float64()) for name in ("x_m", "y_m", "z_m", "yaw_rad")),
        *((name, pa.float64()) for name in ("lat_deg", "lon_deg", "alt_m")),
        ("agent_action", _ACTION),
        ("human_action", _ACTION),
        ("executed_action", _ACTION),
        ("branch_probs", pa.list_(pa.float64())),
        ("agent_logp", pa.float64()),
        ("intervened", pa.bool_()),
        ("label", pa.float64()),
        ("true_reward", pa.float64()),
        ("estimated_reward", pa.float64()),
        ("checkpoint_sha256", pa.string()),
        ("decided_by", pa.string()),
        ("decision_source", pa.string()),
        ("decision_latency_ms", pa.float64()),
        ("done", pa.bool_()),
        ("end_reason", pa.string()),
        ("excluded", pa.bool_()),
        ("recorded_at", pa.timestamp("us", tz="UTC")),
    ]
)

RELABEL_SCHEMA = pa.schema(
    [
        ("sortie", pa.int32()),
        ("t", pa.int32()),
        ("revision", pa.int32()),
        ("author", pa.string()),
        ("author_role", pa.string()),
        ("created_at", pa.timestamp("us", tz="UTC")),
        ("reason", pa.string()),
        ("human_action", _ACTION),
        ("intervened", pa.bool_()),
        ("label", pa.float64()),
        ("excluded", pa.bool_()),
    ]
)


def export_parquet(
    session: Session, sortie_ids: Sequence[int], out_dir: Path | str, *, frames: FrameStore
) -> dict[str, int]:
    """Write the sorties to ``out_dir`` (must be empty or new); returns row counts."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"export directory {out} is not empty")
    names = NameMaps(session)
    exported = FrameStore(out / FRAMES_DIR)
    sorties, steps, relabels = [], [], []
    for index, rows in enumerate(load_sorties(session, sortie_ids)):
        s = rows.sortie
        sorties.append(
            {
                "sortie": index,
                "vehicle": rows.vehicle.name,
                "vehicle_kind": rows.vehicle.kind,
                "scenario": _json(scenario_fields(rows.scenario)),
                "start_checkpoint_sha256": names.checkpoint_sha(s.start_checkpoint_id),
                "overseer": names.username(s.overseer_id),
                "ic_seed": s.ic_seed,
                "config": _json(s.config),
                "started_at": s.started_at,
                "ended_at": s.ended_at,
                "end_reason": _str(s.end_reason),
                "final_obs": _bits(s.final_obs_bits),
                "notes": s.notes,
            }
        )
        t_of = {}
        for step in rows.steps:
            t_of[step.id] = step.t
            steps.append(_step_dict(index, step, names, frames, exported))
        for r in rows.relabels:
            relabels.append(
                {
                    "sortie": index,
                    "t": t_of[r.step_id],
                    "revision": r.revision,
                    "author": names.username(r.author_id),
                    "author_role": names.role(r.author_id),
                    "created_at": r.created_at,
                    "reason": r.reason,
                    "human_action": _action_list(r.human_action),
                    "intervened": r.intervened,
                    "label": r.label,
                    "excluded": r.excluded,
                }
            )
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(sorties, schema=SORTIE_SCHEMA), out / "sorties.parquet")
    pq.write_table(pa.Table.from_pylist(steps, schema=STEP_SCHEMA), out / "steps.parquet")
    pq.write_table(pa.Table.from_pylist(relabels, schema=RELABEL_SCHEMA), out / "relabels.parquet")
    counts = {"sorties": len(sorties), "steps": len(steps), "relabels": len(relabels)}
    manifest = {"format": "spar-sorties-parquet", "version": EXPORT_FORMAT_VERSION, **counts}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return counts


def import_parquet(session: Session, in_dir: Path | str, *, frames: FrameStore) -> list[int]:
    """Import an export into this store; returns the new sortie ids in export order."""
    src = Path(in_dir)
    _check_manifest(src)
    try:
        sorties = pq.read_table(src / "sorties.parquet").to_pylist()
        steps = pq.read_table(src / "steps.parquet").to_pylist()
        relabels = pq.read_table(src / "relabels.parquet").to_pylist()
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"cannot read the Parquet export in {src}: {exc}") from exc
    names = NameMaps(session)
    try:
        new_ids = [_insert_sortie(session, names, row) for row in sorties]
        values = []
        for row in steps:
            record = _step_record(row, names, frames, src)
            values.append(
                {**step_row(new_ids[row["sortie"]], record), "recorded_at": row["recorded_at"]}
            )
        step_ids: dict[tuple[int, int], int] = {}
        if values:
            table = cast(Table, Step.__table__)
            stmt = insert(table).returning(table.c.id, sort_by_parameter_order=True)
            inserted = session.execute(stmt, values).scalars().all()
            for row, step_id in zip(steps, inserted, strict=True):
                step_ids[(row["sortie"], row["t"])] = int(step_id)
        for row in relabels:
            session.add(
                Relabel(
                    step_id=step_ids[(row["sortie"], row["t"])],
                    revision=row["revision"],
                    author_id=names.user_id(row["author"], row["author_role"]),
                    created_at=row["created_at"],
                    reason=row["reason"],
                    human_action=_action_index(row["human_action"], "relabel human action"),
                    intervened=row["intervened"],
                    label=row["label"],
                    excluded=row["excluded"],
                )
            )
        session.commit()
    except Exception:
        session.rollback()
        raise
    return new_ids


def _step_dict(
    index: int, step: Step, names: NameMaps, frames: FrameStore, exported: FrameStore
) -> dict[str, Any]:
    def copy(sha: str | None) -> str | None:
        if sha is None:
            return None
        exported.put_png(frames.get_png(sha))
        return f"{FRAMES_DIR}/{exported.relative_path(sha)}"

    return {
        "sortie": index,
        "t": step.t,
        "obs": unpack_obs(step.obs_bits).tolist(),
        "rgb_path": copy(step.rgb_frame),
        "mask_path": copy(step.mask_frame),
        **{k: getattr(step, k) for k in ("x_m", "y_m", "z_m", "yaw_rad")},
        **{k: getattr(step, k) for k in ("lat_deg", "lon_deg", "alt_m")},
        "agent_action": _action_list(step.agent_action),
        "human_action": _action_list(step.human_action),
        "executed_action": _action_list(step.executed_action),
        "branch_probs": step.branch_probs,
        "agent_logp": step.agent_logp,
        "intervened": step.intervened,
        "label": step.label,
        "true_reward": step.true_reward,
        "estimated_reward": step.estimated_reward,
        "checkpoint_sha256": names.checkpoint_sha(step.checkpoint_id),
        "decided_by": names.username(step.decided_by_id),
        "decision_source": _str(step.decision_source),
        "decision_latency_ms": step.decision_latency_ms,
        "done": step.done,
        "end_reason": _str(step.end_reason),
        "excluded": step.excluded,
        "recorded_at": step.recorded_at,
    }


def _step_record(row: dict[str, Any], names: NameMaps, frames: FrameStore, src: Path) -> StepRecord:
    pose = None
    if row["x_m"] is not None:
        pose = Pose(row["x_m"], row["y_m"], row["z_m"], row["yaw_rad"])
    geo = None
    if row["lat_deg"] is not None:
        geo = GeoPosition(row["lat_deg"], row["lon_deg"], row["alt_m"])
    return StepRecord(
        t=row["t"],
        obs=np.asarray(row["obs"], dtype=np.uint8),
        agent_action=_required_action(row["agent_action"], "agent action"),
        human_action=decode_optional_action(_action_index(row["human_action"], "human action")),
        executed_action=_required_action(row["executed_action"], "executed action"),
        intervened=row["intervened"],
        branch_probs=row["branch_probs"],
        agent_logp=row["agent_logp"],
        label=row["label"],
        true_reward=row["true_reward"],
        estimated_reward=row["estimated_reward"],
        pose=pose,
        geo=geo,
        rgb_frame=_import_frame(row["rgb_path"], frames, src),
        mask_frame=_import_frame(row["mask_path"], frames, src),
        checkpoint_id=names.checkpoint_id(row["checkpoint_sha256"]),
        decided_by_id=names.user_id(row["decided_by"], "overseer"),
        decision_source=row["decision_source"],
        decision_latency_ms=row["decision_latency_ms"],
        done=row["done"],
        end_reason=EndReason(row["end_reason"]) if row["end_reason"] else None,
        excluded=row["excluded"],
    )


def _insert_sortie(session: Session, names: NameMaps, row: dict[str, Any]) -> int:
    scenario = json.loads(row["scenario"]) if row["scenario"] else None
    sortie = Sortie(
        vehicle_id=names.vehicle_id(row["vehicle"], row["vehicle_kind"]),
        scenario_id=names.scenario_id(scenario),
        start_checkpoint_id=names.checkpoint_id(row["start_checkpoint_sha256"]),
        overseer_id=names.user_id(row["overseer"], "overseer"),
        ic_seed=row["ic_seed"],
        config=json.loads(row["config"]) if row["config"] else None,
        started_at=row["started_at"],
        ended_at=row["ended_at"],
        end_reason=EndReason(row["end_reason"]) if row["end_reason"] else None,
        final_obs_bits=pack_obs(np.asarray(row["final_obs"])) if row["final_obs"] else None,
        notes=row["notes"],
    )
    session.add(sortie)
    session.flush()
    return sortie.id


def _import_frame(rel_path: str | None, frames: FrameStore, src: Path) -> str | None:
    if rel_path is None:
        return None
    path = (src / rel_path).resolve()
    if src.resolve() not in path.parents:
        raise InvalidRecordError(f"frame path {rel_path!r} points outside the export")
    # Everything is checked before a byte is written to this store.
    if path.suffix != ".png" or not is_frame_address(path.stem):
        raise InvalidRecordError(f"frame file {rel_path!r} is not named <sha256>.png")
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetError(f"frame file {rel_path} is missing from the export") from exc
    if hashlib.sha256(data).hexdigest() != path.stem:
        raise InvalidRecordError(f"frame file {rel_path} does not match its sha256 name")
    require_readable_png(data, f"frame file {rel_path}")
    return frames.put_png(data)


def _check_manifest(src: Path) -> None:
    try:
        manifest = json.loads((src / "manifest.json").read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(
            f"{src} is not a SPAR Parquet export (no readable manifest.json)"
        ) from exc
    if manifest.get("format") != "spar-sorties-parquet":
        raise DatasetError(f"{src} is not a SPAR Parquet export")
    if manifest.get("version") != EXPORT_FORMAT_VERSION:
        raise DatasetError(
            f"export format version {manifest.get('version')} is not {EXPORT_FORMAT_VERSION}"
        )


def _action_list(index: int | None) -> list[int] | None:
    return list(decode_action(index)) if index is not None else None


def _action_index(values: list[int] | None, what: str) -> int | None:
    return encode_optional_action(values, what)


def _required_action(values: list[int] | None, what: str) -> list[int]:
    if values is None:
        raise InvalidRecordError(f"{what} is missing")
    encode_action(values, what)
    return values


def _bits(packed: bytes | None) -> list[int] | None:
    return unpack_obs(packed).tolist() if packed is not None else None


def _json(value: object) -> str | None:
    return json.dumps(value) if value is not None else None


def _str(value: object) -> str | None:
    return str(value) if value is not None else None
