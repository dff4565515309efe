"""The seven HITL methods compared in the paper, and the product default, with their names.

``SPAR-HA`` (anchored SPAR-H) and ``SPAR-Q`` are not in the paper. SPAR-Q is the
product's default method (``core.learn.product_default``): it learns the demonstrated
motion from every label, interventions and answered queries (``core.learn.spar_q``).
SPAR-HA, the previous default, is SPAR-H with an anchor that keeps the executed actions
likely (``core.learn.losses.spar_ha_loss``); it keeps running beside it.
"""

from __future__ import annotations

from enum import Enum


class UnknownMethodError(ValueError):
    """A method name that is none of the known methods."""


class Method(Enum):
    """A HITL retraining method; ``value`` is the paper's name."""

    SPAR_H = "SPAR-H"
    SPAR_P = "SPAR-P"
    SPAR_R = "SPAR-R"
    SPAR_D = "SPAR-D"
    IWR = "IWR"
    HG_DAGGER = "HG-DAgger"
    COACH = "COACH"
    SPAR_HA = "SPAR-HA"  # the previous product default; not one of the paper's seven
    SPAR_Q = "SPAR-Q"  # the product default (core.learn.spar_q); not one of the seven

    @classmethod
    def paper_methods(cls) -> list[Method]:
        """The seven methods the paper compares, in its order."""
        return [m for m in cls if m not in (cls.SPAR_HA, cls.SPAR_Q)]

    @classmethod
    def parse(cls, name: str | Method) -> Method:
        """'SPAR-H', 'spar_h', 'spar-h', 'hg_dagger', ... -> Method; else a clear error."""
        if isinstance(name, Method):
            return name
        key = str(name).strip().upper().replace("_", "-")
        for m in cls:
            if key in (m.value.upper(), m.name.replace("_", "-")):
                return m
        valid = ", ".join(m.value for m in cls)
        raise UnknownMethodError(f"unknown method {name!r}; valid names: {valid}")

    @property
    def learns_reward(self) -> bool:
        """Methods whose reward head is trained by BT on D_pref (Eq. spar-r)."""
        return self in (Method.SPAR_H, Method.SPAR_R, Method.SPAR_HA)

    @property
    def uses_focops(self) -> bool:
        """Methods whose policy gets the FOCOPS surrogate under R_phi on m=0 steps."""
        return self in (Method.SPAR_H, Method.SPAR_R, Method.SPAR_HA)

    @property
    def needs_preferences(self) -> bool:
        """Methods with nothing to learn when D_pref is empty."""
        return self in (Method.SPAR_P, Method.SPAR_D)

    @property
    def needs_interventions(self) -> bool:
        """Imitation methods with nothing to learn when no step was intervened."""
        return self in (Method.IWR, Method.HG_DAGGER, Method.SPAR_HA)

    @property
    def needs_labels(self) -> bool:
        """Methods with nothing to learn when no step is labelled (intervened or answered)."""
        return self is Method.SPAR_Q
