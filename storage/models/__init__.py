"""All tables of the store; importing this package registers them on ``Base.metadata``."""

from storage.models.base import Base
from storage.models.checkpoints import (
    Checkpoint,
    CheckpointBlob,
    CheckpointSortie,
    CheckpointStatus,
)
from storage.models.events import AuditEvent, FailsafeEvent
from storage.models.fleet import Scenario, ScenarioKind, Vehicle
from storage.models.jobs import JobStatus, RetrainJob
from storage.models.servers import ConsoleServer
from storage.models.sorties import DecisionSource, Relabel, Sortie, SortieDeletionPermit, Step
from storage.models.users import ApiToken, Role, User

__all__ = [
    "ApiToken",
    "AuditEvent",
    "Base",
    "Checkpoint",
    "CheckpointBlob",
    "CheckpointSortie",
    "CheckpointStatus",
    "ConsoleServer",
    "DecisionSource",
    "FailsafeEvent",
    "JobStatus",
    "Relabel",
    "RetrainJob",
    "Role",
    "Scenario",
    "ScenarioKind",
    "Sortie",
    "SortieDeletionPermit",
    "Step",
    "User",
    "Vehicle",
]
