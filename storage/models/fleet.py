"""What flies and where: vehicles and scenarios (a simulated river or a real site)."""

from __future__ import annotations

from enum import StrEnum

from sqlalchemy import CheckConstraint, Float, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from storage.models.base import Base, BigId, str_enum


class ScenarioKind(StrEnum):
    SIM = "sim"
    SITE = "site"


class Vehicle(Base):
    __tablename__ = "vehicles"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    kind: Mapped[str] = mapped_column(String(32))  # "sim", "px4-sitl", "real", ...
    description: Mapped[str | None] = mapped_column(Text)


class Scenario(Base):
    __tablename__ = "scenarios"
    __table_args__ = (
        CheckConstraint(
            "(kind = 'sim' AND preset IS NOT NULL AND river_seed IS NOT NULL)"
            " OR (kind = 'site' AND site_name IS NOT NULL)",
            name="sim_or_site",
        ),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    kind: Mapped[ScenarioKind] = mapped_column(str_enum(ScenarioKind, "scenario_kind"))
    preset: Mapped[str | None] = mapped_column(String(32))
    river_seed: Mapped[int | None] = mapped_column(Integer)
    site_name: Mapped[str | None] = mapped_column(String(128))
    origin_lat_deg: Mapped[float | None] = mapped_column(Float)
    origin_lon_deg: Mapped[float | None] = mapped_column(Float)
    origin_alt_m: Mapped[float | None] = mapped_column(Float)
    description: Mapped[str | None] = mapped_column(Text)
