"""A checkpoint's bytes, kept in the database and checked against the registry on every read.

The one way the product reads or writes a registered checkpoint's bytes. Since migration
0008 they live in ``checkpoint_blobs`` (BLOB on SQLite, BYTEA on PostgreSQL), written in
the transaction that registers the row, so a worker or a server on another host needs only
the database URL: no shared data directory.

Every read checks the bytes before they are handed on: the seal ``core.model.checkpoint``
writes (a header with the sha256 of the payload) must be intact, and that sha256 must be
the registry's. A corrupted blob is refused (``CorruptCheckpointError``) with the
checkpoint's id and both hashes, never loaded.

Rows registered before 0008 named a file (``path``). The migration copied every such file
it could read into the database; a row whose file it could not find (another host's data
directory) keeps a read path: ``read_checkpoint_bytes`` reads the file, checks it the same
way and stores it in the database then, so each legacy file is needed once, by one host.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.errors import StorageError
from storage.models import Checkpoint, CheckpointBlob

MAGIC = b"SPAR-CKPT 1\n"  # core.model.checkpoint.MAGIC: the sealed file's first line


class CorruptCheckpointError(StorageError):
    """A registered checkpoint's bytes are missing, torn or not the registry's; says which."""


def sealed_sha256(data: bytes) -> str:
    """The sha256 the bytes are sealed with, once checked against their payload.

    ``CorruptCheckpointError`` unless ``data`` starts with the checkpoint header, names a
    sha256 and its payload hashes to it.
    """
    if not data.startswith(MAGIC):
        raise CorruptCheckpointError("not a SPAR checkpoint (no SPAR-CKPT header)")
    head, sep, body = data[len(MAGIC) :].partition(b"\n")
    stored = head.decode(errors="replace")
    if not sep or len(stored) != 64:
        raise CorruptCheckpointError("malformed sha256 line")
    actual = hashlib.sha256(body).hexdigest()
    if actual != stored:
        raise CorruptCheckpointError(
            f"payload hashes to {actual[:12]}..., its seal says {stored[:12]}...:"
            " the bytes were modified or truncated"
        )
    return actual


def check_bytes(data: bytes, sha256: str, what: str) -> None:
    """Refuse (``CorruptCheckpointError``) bytes whose seal is broken or not ``sha256``."""
    try:
        sealed = sealed_sha256(data)
    except CorruptCheckpointError as exc:
        raise CorruptCheckpointError(f"{what}: {exc}") from exc
    if sealed != sha256:
        raise CorruptCheckpointError(
            f"{what}: the bytes hash to {sealed}, the registry holds {sha256}"
        )


def put_checkpoint_bytes(session: Session, checkpoint: Checkpoint, data: bytes) -> None:
    """Add the bytes of ``checkpoint`` (checked against its sha256) to the session; the
    caller's commit writes them with the row."""
    check_bytes(data, checkpoint.sha256, f"checkpoint {checkpoint.id}")
    session.add(CheckpointBlob(checkpoint_id=checkpoint.id, size=len(data), data=data))


def stored_size(session: Session, checkpoint_id: int) -> int | None:
    """The byte count of a stored checkpoint, without reading its bytes (None: no blob)."""
    stmt = select(CheckpointBlob.size).where(CheckpointBlob.checkpoint_id == checkpoint_id)
    return session.scalar(stmt)


def stored_bytes(session: Session, checkpoint_id: int) -> bytes | None:
    """The stored bytes *unchecked* (None: no blob), for a reader that checks them itself
    and reports a mismatch (the validation gate's hash check)."""
    stmt = select(CheckpointBlob.data).where(CheckpointBlob.checkpoint_id == checkpoint_id)
    data = session.scalar(stmt)
    return bytes(data) if data is not None else None


def read_checkpoint_bytes(
    session: Session, checkpoint: Checkpoint, *, data_dir: Path | None = None
) -> bytes:
    """The checked bytes of a registered checkpoint: its blob, read once in one query.

    A pre-0008 row without a blob is read from its file (``legacy_file``; relative paths
    inside ``data_dir`` when given) and, once it checks out, stored in the database.
    ``CorruptCheckpointError`` when neither exists or the bytes are not the registry's.
    """
    what = f"checkpoint {checkpoint.id}"
    data = stored_bytes(session, checkpoint.id)
    if data is not None:
        check_bytes(data, checkpoint.sha256, what)
        return data
    if not checkpoint.path:
        raise CorruptCheckpointError(f"{what}: no bytes are stored for it")
    path = legacy_file(checkpoint.path, data_dir)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CorruptCheckpointError(
            f"{what}: registered before checkpoints moved into the database, and its file"
            f" {path} cannot be read here ({exc.strerror}); run `spar db upgrade` or any"
            " server or worker once on the host that holds it"
        ) from exc
    check_bytes(data, checkpoint.sha256, f"{what}: file {path}")
    put_checkpoint_bytes(session, checkpoint, data)
    try:
        session.commit()  # adopted: from now on no host needs the file
    except IntegrityError:  # another host adopted it at the same moment: same bytes
        session.rollback()
    return data


def legacy_file(stored: str, data_dir: Path | None) -> Path:
    """A pre-0008 registry path: absolute as is; relative ones inside the data directory if
    there, else relative to the working directory (how the shipped novice was registered)."""
    path = Path(stored)
    if path.is_absolute() or data_dir is None or not (data_dir / path).exists():
        return path
    return data_dir / path
