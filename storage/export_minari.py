"""Export sorties as a Minari dataset (the Farama offline-RL standard) and import one back.

One Minari episode per sortie, relabels applied (the training view):
observations are the 256-bit grids (T+1 of them, the last being the observation after
the final step), actions are the executed 4-vectors a^e, rewards the simulator's reward
(0 where unknown, see ``infos["true_reward_known"]``). ``infos[k][t]`` describes the
decision at observation t: a^a, a^h (-1s when none), m, f, exclusion, the agent's log-prob,
and the decision as recorded (``recorded_*``) when a relabel changed it; the entry at
index T is padding. The dataset is written under a directory given by the caller,
never to ``~/.minari`` and never downloaded.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import minari
import numpy as np
from minari import MinariDataset
from minari.data_collector import EpisodeBuffer
from minari.dataset.minari_storage import MinariStorage
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.actions import N_BRANCHES, N_CHOICES
from core.buffer import OBS_BITS, HitlStep
from core.end_reasons import EndReason
from storage.codec import decode_action, encode_action, unpack_obs
from storage.dataset import build_buffer, to_hitl_step
from storage.errors import DatasetError, InvalidRecordError
from storage.fleet import get_or_create_vehicle
from storage.models import Relabel, Step
from storage.portable import NameMaps, load_sorties, scenario_fields
from storage.recorder import SortieRecorder, StepRecord
from storage.relabels import relabel_step

DEFAULT_DATASET_ID = "spar/sorties-v0"
NO_ACTION = (-1,) * N_BRANCHES
END_REASONS = list(EndReason)


def observation_space() -> gym.spaces.MultiBinary:
    """The 16x16 patch grid, flattened row-major."""
    return gym.spaces.MultiBinary(OBS_BITS)


def action_space() -> gym.spaces.MultiDiscrete:
    """MultiDiscrete([3, 3, 3, 3]): vertical, yaw, longitudinal, lateral."""
    return gym.spaces.MultiDiscrete([N_CHOICES] * N_BRANCHES)


def export_minari(
    session: Session,
    sortie_ids: Sequence[int],
    out_dir: Path | str,
    *,
    dataset_id: str = DEFAULT_DATASET_ID,
) -> MinariDataset:
    """Write the sorties as a Minari dataset in ``out_dir`` (must be empty or new)."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"export directory {out} is not empty")
    buffer = build_buffer(session, sortie_ids)
    names = NameMaps(session)
    episodes, sortie_meta = [], []
    for index, (rows, steps) in enumerate(
        zip(load_sorties(session, sortie_ids), buffer.episodes, strict=True)
    ):
        latest = _latest(rows.relabels)
        recorded = [to_hitl_step(step, None) for step in rows.steps]
        final_obs = (
            unpack_obs(rows.sortie.final_obs_bits)
            if rows.sortie.final_obs_bits is not None
            else steps[-1].obs  # no observation after the last step was recorded
        )
        episodes.append(_episode(index, rows.sortie.ic_seed, steps, recorded, final_obs))
        sortie_meta.append(
            {
                "vehicle": rows.vehicle.name,
                "vehicle_kind": rows.vehicle.kind,
                "scenario": scenario_fields(rows.scenario),
                "ic_seed": rows.sortie.ic_seed,
                "end_reason": str(rows.sortie.end_reason) if rows.sortie.end_reason else None,
                "final_obs_recorded": rows.sortie.final_obs_bits is not None,
                "relabel_authors": sorted(
                    {names.username(r.author_id) or "" for r in latest.values()}
                ),
            }
        )
    data_path = out / "data"
    data_path.mkdir(parents=True)
    storage = MinariStorage.new(
        data_path,
        observation_space=observation_space(),
        action_space=action_space(),
        data_format="arrow",  # pyarrow is a dependency already; HDF5 would need h5py
    )
    storage.update_metadata(
        {
            "dataset_id": dataset_id,
            "minari_version": minari.__version__,
            "algorithm_name": "SPAR HITL sorties",
            "spar_sorties": json.dumps(sortie_meta),
            "spar_end_reasons": json.dumps([str(r) for r in END_REASONS]),
        }
    )
    storage.update_episodes(episodes)
    return MinariDataset(data_path)


def import_minari(
    session: Session,
    dataset_dir: Path | str,
    *,
    importer_id: int,
    recorder: SortieRecorder,
) -> list[int]:
    """Import a dataset written by ``export_minari``; returns the new sortie ids.

    Steps are recorded with the decision as it was taken live; where the export says a
    relabel changed it, one revision authored by ``importer_id`` restores the training
    view, so the dataset builder gives the exported buffer back. Each sortie is its own
    set of transactions: a failure part-way leaves the sorties imported so far.
    """
    data_path = Path(dataset_dir) / "data"
    try:
        dataset = MinariDataset(data_path)
        meta = json.loads(MinariStorage.read_raw_metadata(data_path)["spar_sorties"])
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"{dataset_dir} is not a SPAR Minari export: {exc}") from exc
    names = NameMaps(session)
    new_ids = []
    for episode, info in zip(dataset.iterate_episodes(), meta, strict=True):
        vehicle = get_or_create_vehicle(session, name=info["vehicle"], kind=info["vehicle_kind"])
        scenario_id = names.scenario_id(info["scenario"])
        session.commit()
        sortie_id = recorder.start_sortie(
            vehicle_id=vehicle.id, scenario_id=scenario_id, ic_seed=info["ic_seed"]
        )
        records, revisions = _records(episode)
        recorder.record_steps(sortie_id, records)
        end_reason = info["end_reason"]
        recorder.end_sortie(
            sortie_id,
            end_reason=EndReason(end_reason) if end_reason else None,
            final_obs=episode.observations[-1] if info["final_obs_recorded"] else None,
        )
        for t, revision in revisions.items():
            step_id = _step_id(session, sortie_id, t)
            relabel_step(
                session,
                step_id=step_id,
                author_id=importer_id,
                reason=f"imported from Minari dataset {dataset.spec.dataset_id}",
                **revision,
            )
        new_ids.append(sortie_id)
    return new_ids


def _episode(
    index: int,
    ic_seed: int | None,
    steps: list[HitlStep],
    recorded: list[HitlStep],
    final_obs: np.ndarray,
) -> EpisodeBuffer:
    def pad(values: list[Any], filler: Any) -> list[Any]:
        return [*values, filler]

    def actions(values: list[tuple[int, ...] | None]) -> np.ndarray:
        rows = [v if v is not None else NO_ACTION for v in values]
        return np.asarray(pad(rows, NO_ACTION), dtype=np.int64)

    infos = {
        "agent_action": actions([s.agent_action for s in steps]),
        "human_action": actions([s.human_action for s in steps]),
        "intervened": pad([bool(s.intervened) for s in steps], False),
        "label": pad([float(s.label) for s in steps], 0.0),
        "excluded": pad([bool(s.excluded) for s in steps], False),
        "relabelled": pad([bool(s.relabelled) for s in steps], False),
        "agent_logp": pad([float(s.agent_logp) for s in steps], 0.0),
        "true_reward_known": pad([s.true_reward is not None for s in steps], False),
        "done": pad([bool(s.done) for s in steps], False),
        "end_reason": pad([_reason_code(s.end_reason) for s in steps], -1),
        "recorded_human_action": actions([r.human_action for r in recorded]),
        "recorded_intervened": pad([bool(r.intervened) for r in recorded], False),
        "recorded_label": pad([float(r.label) for r in recorded], 0.0),
        "recorded_excluded": pad([bool(r.excluded) for r in recorded], False),
    }
    truncated = [
        bool(s.done and s.end_reason is not None and s.end_reason.is_truncation) for s in steps
    ]
    terminated = [bool(s.done) and not tr for s, tr in zip(steps, truncated, strict=True)]
    return EpisodeBuffer(
        id=index,
        seed=ic_seed,
        observations=np.stack([*(s.obs for s in steps), final_obs]).astype(np.int8),
        actions=np.asarray([s.executed_action for s in steps], dtype=np.int64),
        rewards=[float(s.true_reward or 0.0) for s in steps],
        terminations=terminated,
        truncations=truncated,
        infos=infos,
    )


def _records(episode: Any) -> tuple[list[StepRecord], dict[int, dict[str, Any]]]:
    info = episode.infos
    n = len(episode.actions)
    records, revisions = [], {}
    for t in range(n):
        recorded_human = _optional_action(info["recorded_human_action"][t])
        known = bool(info["true_reward_known"][t])
        records.append(
            StepRecord(
                t=t,
                obs=np.asarray(episode.observations[t], dtype=np.uint8),
                agent_action=tuple(int(v) for v in info["agent_action"][t]),
                human_action=recorded_human,
                executed_action=tuple(int(v) for v in episode.actions[t]),
                intervened=bool(info["recorded_intervened"][t]),
                agent_logp=float(info["agent_logp"][t]),
                label=float(info["recorded_label"][t]),
                true_reward=float(episode.rewards[t]) if known else None,
                done=bool(info["done"][t]),
                end_reason=_reason(int(info["end_reason"][t])),
                excluded=bool(info["recorded_excluded"][t]),
            )
        )
        if bool(info["relabelled"][t]):
            revisions[t] = {
                "human_action": _optional_action(info["human_action"][t]),
                "intervened": bool(info["intervened"][t]),
                "label": float(info["label"][t]),
                "excluded": bool(info["excluded"][t]),
            }
    return records, revisions


def _step_id(session: Session, sortie_id: int, t: int) -> int:
    step_id = session.scalar(select(Step.id).where(Step.sortie_id == sortie_id, Step.t == t))
    if step_id is None:
        raise InvalidRecordError(f"imported sortie {sortie_id} has no step t={t}")
    return step_id


def _latest(relabels: list[Relabel]) -> dict[int, Relabel]:
    latest: dict[int, Relabel] = {}
    for r in relabels:
        if r.step_id not in latest or r.revision > latest[r.step_id].revision:
            latest[r.step_id] = r
    return latest


def _optional_action(values: np.ndarray) -> tuple[int, ...] | None:
    action = tuple(int(v) for v in values)
    return None if action == NO_ACTION else decode_action(encode_action(action, "imported action"))


def _reason_code(reason: EndReason | None) -> int:
    return END_REASONS.index(reason) if reason is not None else -1


def _reason(code: int) -> EndReason | None:
    if code == -1:
        return None
    if not 0 <= code < len(END_REASONS):
        raise InvalidRecordError(f"unknown end-reason code {code} in the dataset")
    return END_REASONS[code]
