"""Imported real sites on disk: ``<data dir>/sites/<name>.json`` (``spar sites import``)."""

from __future__ import annotations

import json
from pathlib import Path

from core.vehicle.sites import SiteGeometry

SITES_DIR = "sites"


def geometry_path(data_dir: Path, name: str) -> Path:
    """Where a site's projected geometry lives."""
    return data_dir / SITES_DIR / f"{name.replace(' ', '_')}.json"


def load_site(data_dir: Path, name: str) -> SiteGeometry:
    """An imported site's geometry (its fence and its river for the map)."""
    return SiteGeometry.from_json(json.loads(geometry_path(data_dir, name).read_text()))
