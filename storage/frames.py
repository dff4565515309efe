"""Content-addressed frame files (RGB and mask PNGs) under the data directory.

A frame's address is the sha256 of its PNG bytes; files live at ``<root>/ab/<sha>.png``.
Writing is atomic (temporary file, fsync, rename, fsync of the directory) so a step never
references a torn or vanished file, even after a power cut. Reading checks the bytes
against the address: a corrupt file is reported (``CorruptFrameError``), and putting the
same content again replaces it. Only PNG bytes are stored.
Masks are stored as 8-bit greyscale (value x 255): a 0/1 mask round-trips exactly.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from storage.errors import CorruptFrameError, InvalidRecordError, NotFoundError

_SHA256 = re.compile(r"[0-9a-f]{64}")  # used with fullmatch: "$" would let a "\n" through
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def is_frame_address(value: object) -> bool:
    """Whether ``value`` is a frame address: exactly 64 lowercase hex digits."""
    return isinstance(value, str) and _SHA256.fullmatch(value) is not None


def require_readable_png(data: bytes, what: str) -> None:
    """Refuse bytes that are not a PNG a reader can decode (imports: foreign files)."""
    if not data.startswith(PNG_SIGNATURE):
        raise InvalidRecordError(f"{what} is not a PNG file")
    _decode_png(data, cv2.IMREAD_UNCHANGED, what)


class FrameStore:
    """PNG files addressed by content under ``root``."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        self._shards: set[Path] = set()  # shard directories known to exist (and synced)

    def path_of(self, sha256: str) -> Path:
        """Where the frame with this address lives (whether or not it exists)."""
        if not is_frame_address(sha256):
            raise InvalidRecordError(f"not a frame address: {sha256!r}")
        return self.root / sha256[:2] / f"{sha256}.png"

    def relative_path(self, sha256: str) -> str:
        """Path relative to the store root, for exports."""
        return self.path_of(sha256).relative_to(self.root).as_posix()

    def put_rgb(self, rgb: np.ndarray) -> str:
        """Store an (H, W, 3) uint8 RGB image; returns its sha256 address."""
        return self.put_png(encode_rgb_png(rgb))

    def put_mask(self, mask: np.ndarray) -> str:
        """Store an (H, W) mask with values in [0, 1] (float) or a uint8 0..255 mask."""
        return self.put_png(encode_mask_png(mask))

    def put_png(self, png: bytes) -> str:
        """Store already-encoded PNG bytes (used by imports); returns the sha256 address.

        A file already at that address is kept if its bytes are right and replaced if
        they are not (a corrupt frame is repaired by putting its content again).
        """
        return self.put_pngs([png])[0]

    def put_pngs(self, pngs: Sequence[bytes]) -> list[str]:
        """Store several PNGs (a step's frames) as ``put_png`` does each; their addresses.

        Every file is synced before its rename, and each directory once after all the
        renames in it: as durable as one ``put_png`` each, with fewer syncs.
        """
        checked = [_checked_png(png) for png in pngs]  # refuse anything before writing
        renamed_in: dict[Path, None] = {}
        shas = []
        for png, sha in checked:
            shas.append(sha)
            target = self.path_of(sha)
            if _holds(target, png):
                continue
            self._make_shard(target.parent)
            try:
                _write_synced(target, png)
            except FileNotFoundError:  # the shard was removed behind this store's back
                self._shards.discard(target.parent)
                self._make_shard(target.parent)
                _write_synced(target, png)
            renamed_in[target.parent] = None
        # The renames live in the directories: without this a power cut may forget them.
        for directory in renamed_in:
            _fsync_dir(directory)
        return shas

    def _make_shard(self, shard: Path) -> None:
        if shard in self._shards:
            return
        if not shard.is_dir():
            shard.mkdir(parents=True, exist_ok=True)
            _fsync_dir(shard.parent)  # the new shard directory's own entry
        self._shards.add(shard)

    def get_png(self, sha256: str) -> bytes:
        """The PNG bytes of a stored frame, checked against their address."""
        path = self.path_of(sha256)
        try:
            data = path.read_bytes()
        except FileNotFoundError as exc:
            raise NotFoundError(f"frame {sha256} is not in the frame store at {self.root}") from exc
        if hashlib.sha256(data).hexdigest() != sha256:
            raise CorruptFrameError(
                f"frame file {path} is corrupt (content does not match its sha256);"
                " putting the same frame again repairs it"
            )
        return data

    def get_rgb(self, sha256: str) -> np.ndarray:
        """An RGB frame as (H, W, 3) uint8."""
        bgr = _decode_png(self.get_png(sha256), cv2.IMREAD_COLOR)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def get_mask(self, sha256: str) -> np.ndarray:
        """A mask as (H, W) float32 in [0, 1]."""
        grey = _decode_png(self.get_png(sha256), cv2.IMREAD_GRAYSCALE)
        return grey.astype(np.float32) / 255.0


def _holds(path: Path, content: bytes) -> bool:
    """Whether ``path`` exists with exactly these bytes."""
    try:
        if path.stat().st_size != len(content):
            return False
        return path.read_bytes() == content
    except FileNotFoundError:
        return False


def _checked_png(png: object) -> tuple[bytes, str]:
    """``png`` as bytes with its address; ``InvalidRecordError`` unless it is PNG bytes."""
    if not isinstance(png, bytes | bytearray | memoryview):
        raise InvalidRecordError(f"PNG bytes expected, got {type(png).__name__}")
    data = bytes(png)
    if not data.startswith(PNG_SIGNATURE):
        raise InvalidRecordError("not a PNG (the frame store keeps PNG files only)")
    return data, hashlib.sha256(data).hexdigest()


_tmp_names = itertools.count()


def _write_synced(target: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``target``, sync it, rename it into place."""
    while True:  # a name no other writer (thread, process, earlier crash) holds
        tmp = target.parent / f".tmp-{os.getpid()}-{next(_tmp_names)}-{target.name}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            break
        except FileExistsError:
            continue
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def frame_address(png: bytes) -> str:
    """The address ``put_png`` stores these PNG bytes under (their sha256)."""
    return hashlib.sha256(png).hexdigest()


def encode_rgb_png(rgb: np.ndarray) -> bytes:
    """The PNG bytes ``put_rgb`` stores for an (H, W, 3) uint8 RGB image."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InvalidRecordError(f"an RGB frame is (H, W, 3) uint8, got {arr.shape} {arr.dtype}")
    return _encode_png(cv2.cvtColor(arr, cv2.COLOR_RGB2BGR))


def encode_mask_png(mask: np.ndarray) -> bytes:
    """The PNG bytes ``put_mask`` stores: [0, 1] floats scaled to 0..255, uint8 as is."""
    arr = np.asarray(mask)
    if arr.ndim != 2:
        raise InvalidRecordError(f"a mask is (H, W), got {arr.shape}")
    if arr.dtype != np.uint8:
        if not np.all(np.isfinite(arr)) or arr.min() < 0.0 or arr.max() > 1.0:
            raise InvalidRecordError("a float mask must hold values in [0, 1]")
        arr = np.rint(arr * 255.0).astype(np.uint8)
    return _encode_png(arr)


def _encode_png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise InvalidRecordError("PNG encoding failed")
    return buf.tobytes()


def _decode_png(data: bytes, flags: int, what: str = "frame file") -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if image is None:
        raise InvalidRecordError(f"{what} is not a readable PNG")
    return image
