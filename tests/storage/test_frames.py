"""The content-addressed frame store: exact addresses, PNG only, corruption found and repaired."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from storage.errors import CorruptFrameError, InvalidRecordError, NotFoundError
from storage.frames import FrameStore, is_frame_address


def _rgb(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (24, 32, 3), dtype=np.uint8)


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []


def test_an_address_is_matched_whole(tmp_path):
    frames = FrameStore(tmp_path)
    sha = frames.put_rgb(_rgb())
    assert frames.path_of(sha) == tmp_path / sha[:2] / f"{sha}.png"
    for bad in (sha + "\n", "\n" + sha, sha.upper(), sha[:-1], sha + "0", f"../{sha[3:]}", 42):
        assert not is_frame_address(bad)
        with pytest.raises(InvalidRecordError, match="not a frame address"):
            frames.path_of(bad)  # type: ignore[arg-type]
        with pytest.raises(InvalidRecordError):
            frames.get_png(bad)  # type: ignore[arg-type]
    with pytest.raises(NotFoundError):
        frames.get_png("0" * 64)


def test_only_png_bytes_are_stored(tmp_path):
    frames = FrameStore(tmp_path / "frames")
    for data in (b"GIF89a not a png", b"", b"\x89PNG but not the signature"):
        with pytest.raises(InvalidRecordError, match="not a PNG"):
            frames.put_png(data)
    assert _files(tmp_path) == []


def test_a_corrupt_frame_is_detected_on_read_and_repaired_by_putting_it_again(tmp_path):
    frames = FrameStore(tmp_path)
    rgb = _rgb(1)
    sha = frames.put_rgb(rgb)
    path = frames.path_of(sha)
    good = path.read_bytes()
    for damaged in (good[:-1] + bytes([good[-1] ^ 1]), good[: len(good) // 2]):
        path.write_bytes(damaged)  # bit rot (same size) or a torn copy (shorter)
        with pytest.raises(CorruptFrameError, match=r"corrupt.*putting the same frame again"):
            frames.get_rgb(sha)
        assert frames.put_rgb(rgb) == sha
        assert path.read_bytes() == good
        np.testing.assert_array_equal(frames.get_rgb(sha), rgb)
    assert [p.name for p in _files(tmp_path)] == [f"{sha}.png"]  # no temporary file left


def test_the_directory_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    # A rename is only durable once its directory is synced; a file synced before the
    # rename is not enough (ext4 and xfs may forget the entry on a power cut).
    events: list[tuple[str, int]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        info = os.fstat(fd)
        kind = "dir" if stat.S_ISDIR(info.st_mode) else "file"
        events.append((f"fsync-{kind}", info.st_ino))
        real_fsync(fd)

    def replace(src, dst):
        real_replace(src, dst)
        events.append(("replace", os.stat(dst).st_ino))

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    frames = FrameStore(tmp_path / "frames")
    sha = frames.put_rgb(_rgb(2))
    shard = frames.path_of(sha).parent
    kinds = [kind for kind, _ in events]
    assert kinds.index("fsync-file") < kinds.index("replace")
    after = events[kinds.index("replace") + 1 :]
    assert ("fsync-dir", shard.stat().st_ino) in after
    assert ("fsync-dir", (tmp_path / "frames").stat().st_ino) in events  # the new shard
