"""What ``spar serve`` adds around the app: the 3-D map's observers for each sortie."""

from __future__ import annotations

from server.settings import ServerSettings
from server.sorties.manager import ObserverFactory


def console_observers(settings: ServerSettings) -> ObserverFactory | None:
    """Loop observers per sortie (none until the map is wired in)."""
    return None
