"""Exports: a set of sorties to Parquet and to Minari, imported back into a fresh store."""

from __future__ import annotations

import hashlib
import json
import shutil
import uuid

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from sqlalchemy import select

from storage.dataset import build_buffer
from storage.db import make_engine, make_sessionmaker
from storage.errors import DatasetError, InvalidRecordError
from storage.export_minari import export_minari, import_minari
from storage.export_parquet import export_parquet, import_parquet
from storage.frames import FrameStore
from storage.models import Relabel, Role, Step
from storage.recorder import SortieRecorder
from storage.relabels import relabel_step
from storage.users import create_user
from tests.storage.rollouts import record_rollout, sim_rollout, synthetic_rollout
from tests.storage.test_dataset import assert_same_buffer


@pytest.fixture
def stored(engine, session, world, tmp_path):
    """Two sorties, one simulated with frames, with a few relabels on top."""
    frames = FrameStore(tmp_path / "frames-src")
    recorder = SortieRecorder(engine, frames)
    ids = [
        record_rollout(
            recorder,
            sim_rollout(ic_seed=3, max_steps=25),
            vehicle_id=world.vehicle_id,
            scenario_id=world.scenario_id,
            ic_seed=3,
        ),
        record_rollout(
            recorder, synthetic_rollout(seed=9, n_steps=10), vehicle_id=world.vehicle_id
        ),
    ]
    steps = session.scalars(select(Step).where(Step.sortie_id == ids[0]).order_by(Step.t)).all()
    relabel_step(
        session,
        step_id=steps[0].id,
        author_id=world.annotator.id,
        reason="missed",
        intervened=True,
        human_action=(1, 2, 1, 1),
    )
    relabel_step(
        session, step_id=steps[0].id, author_id=world.admin.id, reason="also bad", label=-1.0
    )
    relabel_step(
        session, step_id=steps[1].id, author_id=world.annotator.id, reason="x", excluded=True
    )
    return ids, frames


@pytest.fixture
def fresh(backend, request, tmp_path):
    """A second, empty store of the same backend to import into."""
    other_url = _second_database(backend, request, tmp_path)
    engine = make_engine(other_url)
    with make_sessionmaker(engine)() as session:
        yield engine, session
    engine.dispose()


def _second_database(backend, request, tmp_path) -> str:
    if backend == "sqlite":
        target = tmp_path / "second" / "spar.db"
        target.parent.mkdir()
        shutil.copyfile(request.getfixturevalue("sqlite_template"), target)
        return f"sqlite:///{target}"
    cluster = request.getfixturevalue("pg_cluster")
    name = f"s_{uuid.uuid4().hex[:12]}"
    url = cluster.create_database(name, template=request.getfixturevalue("pg_template"))
    request.addfinalizer(lambda: cluster.drop_database(name))
    return url


def test_parquet_export_imports_back_to_the_same_dataset(session, stored, fresh, tmp_path):
    ids, frames = stored
    counts = export_parquet(session, ids, tmp_path / "export", frames=frames)
    table = pq.read_table(tmp_path / "export" / "steps.parquet")
    assert table.num_rows == counts["steps"] == 35 and counts["relabels"] == 3
    first = table.slice(0, 1).to_pylist()[0]
    assert (tmp_path / "export" / first["rgb_path"]).is_file()  # frames beside, relative path
    assert len(first["obs"]) == 256 and len(first["agent_action"]) == 4

    _, session2 = fresh
    frames2 = FrameStore(tmp_path / "frames-dst")
    new_ids = import_parquet(session2, tmp_path / "export", frames=frames2)
    assert_same_buffer(build_buffer(session2, new_ids), build_buffer(session, ids))
    # originals and the full revision history came across, frames too
    src = session.scalars(select(Step).where(Step.sortie_id == ids[0]).order_by(Step.t)).all()
    dst = session2.scalars(select(Step).where(Step.sortie_id == new_ids[0]).order_by(Step.t)).all()
    assert [(s.intervened, s.rgb_frame, s.mask_frame, s.x_m) for s in src] == [
        (s.intervened, s.rgb_frame, s.mask_frame, s.x_m) for s in dst
    ]
    np.testing.assert_array_equal(
        frames2.get_rgb(dst[3].rgb_frame), frames.get_rgb(src[3].rgb_frame)
    )
    assert len(session2.scalars(select(Relabel)).all()) == 3


def test_minari_export_imports_back_to_the_same_dataset(session, stored, fresh, tmp_path):
    ids, _ = stored
    dataset = export_minari(session, ids, tmp_path / "minari")
    assert dataset.total_episodes == 2 and dataset.total_steps == 35
    episode = next(dataset.iterate_episodes())
    assert episode.observations.shape == (26, 256) and episode.actions.shape == (25, 4)
    assert episode.infos["human_action"].shape == (26, 4)
    want = build_buffer(session, ids)
    np.testing.assert_array_equal(episode.actions[0], want.episodes[0][0].executed_action)

    engine2, session2 = fresh
    importer = create_user(session2, username="importer", role=Role.ADMIN, password=None)
    new_ids = import_minari(
        session2, tmp_path / "minari", importer_id=importer.id, recorder=SortieRecorder(engine2)
    )
    assert_same_buffer(build_buffer(session2, new_ids), want)


def test_exports_refuse_a_non_empty_directory_and_foreign_input(session, stored, tmp_path):
    ids, frames = stored
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        export_parquet(session, ids, tmp_path / "busy", frames=frames)
    with pytest.raises(DatasetError, match="not empty"):
        export_minari(session, ids, tmp_path / "busy")
    assert (tmp_path / "busy" / "keep.txt").read_text() == "mine"
    (tmp_path / "fake").mkdir()
    (tmp_path / "fake" / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DatasetError, match="not a SPAR Parquet export"):
        import_parquet(session, tmp_path / "fake", frames=frames)


def _retarget_first_frame(export_dir, data: bytes, name: str) -> None:
    """Put ``data`` in the export as ``frames/<name>`` and point the first step at it."""
    table = pq.read_table(export_dir / "steps.parquet")
    rows = table.to_pylist()
    rel = f"frames/{name}"
    (export_dir / rel).parent.mkdir(parents=True, exist_ok=True)
    (export_dir / rel).write_bytes(data)
    rows[0]["rgb_path"] = rel
    pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), export_dir / "steps.parquet")


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        ("non_png", "is not a PNG"),
        ("bad_name", "not named <sha256>.png"),
        ("renamed_content", "does not match its sha256 name"),
        ("truncated_png", "not a readable PNG"),
    ],
)
def test_an_import_checks_every_frame_before_writing_anything(
    session, stored, fresh, tmp_path, tamper, message
):
    ids, frames = stored
    export_dir = tmp_path / "export"
    export_parquet(session, ids, export_dir, frames=frames)
    real = next((export_dir / "frames").rglob("*.png")).read_bytes()
    if tamper == "non_png":
        data = b"GIF89a pretending to be a frame"
        _retarget_first_frame(export_dir, data, f"ab/{hashlib.sha256(data).hexdigest()}.png")
    elif tamper == "bad_name":
        _retarget_first_frame(export_dir, real, "ab/frame-0001.png")
    elif tamper == "renamed_content":
        # A valid PNG under another frame's name: the names are the addresses.
        _retarget_first_frame(export_dir, real[:-1] + bytes([real[-1] ^ 1]), f"ab/{'a' * 64}.png")
    else:
        data = real[: len(real) // 2]
        _retarget_first_frame(export_dir, data, f"ab/{hashlib.sha256(data).hexdigest()}.png")
    _, session2 = fresh
    target = FrameStore(tmp_path / "frames-dst")
    with pytest.raises(InvalidRecordError, match=message):
        import_parquet(session2, export_dir, frames=target)
    assert not (tmp_path / "frames-dst").exists()  # the bad frame is the first one read
    assert session2.scalars(select(Step)).all() == []
