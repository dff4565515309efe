"""Scripted overseers: stand-ins for a human in benchmarks and tests."""

from core.overseer.attentive import DEFAULT_ATTENTIVE_MARGIN, AttentiveOverseer
from core.overseer.lookahead import EnvLookahead, KinematicLookahead, Outcome, safety_margin
from core.overseer.scripted import (
    OverseerConfig,
    OverseerConfigError,
    OverseerDecision,
    ScriptedOverseer,
    canonical_candidates,
)

__all__ = [
    "DEFAULT_ATTENTIVE_MARGIN",
    "AttentiveOverseer",
    "EnvLookahead",
    "KinematicLookahead",
    "Outcome",
    "OverseerConfig",
    "OverseerConfigError",
    "OverseerDecision",
    "ScriptedOverseer",
    "canonical_candidates",
    "safety_margin",
]
