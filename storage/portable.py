"""Shared by the exports: the rows of a set of sorties, with names instead of local ids.

Ids differ between databases, so exports refer to vehicles, scenarios and users by name
and to checkpoints by sha256; an import maps them back (creating what is missing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.errors import DatasetError, UnknownSortieError
from storage.models import (
    Checkpoint,
    Relabel,
    Role,
    Scenario,
    ScenarioKind,
    Sortie,
    Step,
    User,
    Vehicle,
)
from storage.users import named

EXPORT_FORMAT_VERSION = 1


@dataclass(frozen=True)
class SortieRows:
    """One sortie with everything that hangs off it."""

    sortie: Sortie
    vehicle: Vehicle
    scenario: Scenario | None
    steps: list[Step]
    relabels: list[Relabel]


def load_sorties(session: Session, sortie_ids: Sequence[int]) -> list[SortieRows]:
    """The sorties in the order given, each with its steps (t order) and relabels."""
    ids = [int(i) for i in sortie_ids]
    if len(set(ids)) != len(ids):
        raise DatasetError(f"sortie ids must not repeat: {ids}")
    out = []
    for sortie_id in ids:
        sortie = session.get(Sortie, sortie_id)
        if sortie is None:
            raise UnknownSortieError(f"sortie {sortie_id} does not exist")
        steps = list(
            session.scalars(select(Step).where(Step.sortie_id == sortie_id).order_by(Step.t))
        )
        relabels = list(
            session.scalars(
                select(Relabel)
                .join(Step, Step.id == Relabel.step_id)
                .where(Step.sortie_id == sortie_id)
                .order_by(Step.t, Relabel.revision)
            )
        )
        vehicle = session.get(Vehicle, sortie.vehicle_id)
        assert vehicle is not None  # foreign key
        scenario = session.get(Scenario, sortie.scenario_id) if sortie.scenario_id else None
        out.append(SortieRows(sortie, vehicle, scenario, steps, relabels))
    return out


class NameMaps:
    """Local ids <-> portable names, cached for one export or import."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self._usernames: dict[int, str] = {}
        self._user_ids: dict[str, int] = {}
        self._checkpoint_shas: dict[int, str] = {}

    def username(self, user_id: int | None) -> str | None:
        if user_id is None:
            return None
        if user_id not in self._usernames:
            user = self.session.get(User, user_id)
            self._usernames[user_id] = user.username if user else ""
        return self._usernames[user_id] or None

    def role(self, user_id: int) -> str:
        user = self.session.get(User, user_id)
        return str(user.role) if user else str(Role.ANNOTATOR)

    def checkpoint_sha(self, checkpoint_id: int | None) -> str | None:
        if checkpoint_id is None:
            return None
        if checkpoint_id not in self._checkpoint_shas:
            ckpt = self.session.get(Checkpoint, checkpoint_id)
            self._checkpoint_shas[checkpoint_id] = ckpt.sha256 if ckpt else ""
        return self._checkpoint_shas[checkpoint_id] or None

    def user_id(self, username: str | None, role: str | None = None) -> int | None:
        """The local user of that name (in any case: ``Olga`` is the local ``olga``);
        created without a password (cannot log in) if new."""
        if not username:
            return None
        if username not in self._user_ids:
            user = self.session.scalar(select(User).where(named(username)))
            if user is None:
                user = User(
                    username=username,
                    role=Role(role or Role.ANNOTATOR),
                    password_hash=None,
                    disabled=False,
                )
                self.session.add(user)
                self.session.flush()
            self._user_ids[username] = user.id
        return self._user_ids[username]

    def checkpoint_id(self, sha256: str | None) -> int | None:
        """The local checkpoint with these weights, or None when it is not in this store."""
        if not sha256:
            return None
        return self.session.scalar(select(Checkpoint.id).where(Checkpoint.sha256 == sha256))

    def vehicle_id(self, name: str, kind: str) -> int:
        """The local vehicle of that name, created if new (flushed, not committed)."""
        found = self.session.scalar(select(Vehicle.id).where(Vehicle.name == name))
        if found is not None:
            return found
        vehicle = Vehicle(name=name, kind=kind)
        self.session.add(vehicle)
        self.session.flush()
        return vehicle.id

    def scenario_id(self, fields: dict[str, object] | None) -> int | None:
        """The local scenario of that name, created from the exported fields if new."""
        if not fields:
            return None
        name = str(fields["name"])
        found = self.session.scalar(select(Scenario.id).where(Scenario.name == name))
        if found is not None:
            return found
        scenario = Scenario(**{**fields, "kind": ScenarioKind(str(fields["kind"]))})
        self.session.add(scenario)
        self.session.flush()
        return scenario.id


def scenario_fields(scenario: Scenario | None) -> dict[str, object] | None:
    """A scenario as plain values (no id), for an export."""
    if scenario is None:
        return None
    return {
        "name": scenario.name,
        "kind": str(scenario.kind),
        "preset": scenario.preset,
        "river_seed": scenario.river_seed,
        "site_name": scenario.site_name,
        "origin_lat_deg": scenario.origin_lat_deg,
        "origin_lon_deg": scenario.origin_lon_deg,
        "origin_alt_m": scenario.origin_alt_m,
        "description": scenario.description,
    }
