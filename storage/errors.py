"""Errors raised by the store: each says what was refused and why; nothing is half-written."""

from __future__ import annotations


class StorageError(Exception):
    """Base of every refusal by the store."""


class DatabaseUnreachableError(StorageError):
    """The database URL is malformed or its server cannot be reached."""


class DatabaseNotMigratedError(StorageError):
    """The database schema is not at the revision this code needs."""


class NotFoundError(StorageError):
    """A referenced row (sortie, step, checkpoint, job, user...) does not exist."""


class UnknownSortieError(NotFoundError):
    """A step or query names a sortie that does not exist."""


class MissingStepError(NotFoundError):
    """A relabel or query names a step that does not exist."""


class InvalidRecordError(StorageError):
    """A value that breaks the store's rules (bad action, bad grid, inconsistent decision)."""


class CorruptFrameError(InvalidRecordError):
    """A frame file whose bytes no longer match its address (put the frame again)."""


class SortieClosedError(StorageError):
    """A step or end was sent for a sortie that has already ended."""


class DeletionRefusedError(StorageError):
    """A delete that would orphan something that depends on the row."""


class CheckpointStateError(StorageError):
    """A checkpoint registry operation that the current statuses do not allow."""


class GateNotPassedError(CheckpointStateError):
    """A promotion of a candidate that has not passed the validation gate, without a reason."""


class JobTransitionError(StorageError):
    """A retrain-job state change that the job's state machine does not allow."""


class DatasetError(StorageError):
    """Stored sorties that cannot form a consistent buffer (gaps, empty sorties)."""


class AuthError(StorageError):
    """Bad credentials, or a user/token request that is not allowed."""
