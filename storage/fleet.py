"""Vehicles and scenarios: created once, referenced by every sortie."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.errors import InvalidRecordError
from storage.models import Scenario, ScenarioKind, Vehicle


def get_or_create_vehicle(
    session: Session, *, name: str, kind: str = "sim", description: str | None = None
) -> Vehicle:
    """The vehicle called ``name``, created if missing."""
    vehicle = session.scalar(select(Vehicle).where(Vehicle.name == name))
    if vehicle is None:
        vehicle = Vehicle(name=name, kind=kind, description=description)
        session.add(vehicle)
        session.commit()
    return vehicle


def get_or_create_sim_scenario(
    session: Session, *, preset: str, river_seed: int, name: str | None = None
) -> Scenario:
    """A simulated river (preset + seed), created if missing."""
    name = name or f"sim:{preset}:{river_seed}"
    scenario = session.scalar(select(Scenario).where(Scenario.name == name))
    if scenario is None:
        scenario = Scenario(
            name=name, kind=ScenarioKind.SIM, preset=preset, river_seed=int(river_seed)
        )
        _add(session, scenario)
    elif scenario.preset != preset or scenario.river_seed != river_seed:
        raise InvalidRecordError(f"scenario {name!r} exists with another preset or seed")
    return scenario


def get_or_create_site_scenario(
    session: Session,
    *,
    site_name: str,
    origin: tuple[float, float, float] | None = None,
    name: str | None = None,
    description: str | None = None,
) -> Scenario:
    """A real site (name and optional lat/lon/alt origin), created if missing."""
    name = name or f"site:{site_name}"
    scenario = session.scalar(select(Scenario).where(Scenario.name == name))
    if scenario is None:
        lat, lon, alt = origin if origin is not None else (None, None, None)
        scenario = Scenario(
            name=name,
            kind=ScenarioKind.SITE,
            site_name=site_name,
            origin_lat_deg=lat,
            origin_lon_deg=lon,
            origin_alt_m=alt,
            description=description,
        )
        _add(session, scenario)
    return scenario


def _add(session: Session, scenario: Scenario) -> None:
    session.add(scenario)
    try:
        session.commit()
    except IntegrityError as exc:
        session.rollback()
        raise InvalidRecordError(f"scenario {scenario.name!r} refused: {exc.orig}") from exc
