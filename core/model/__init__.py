"""The policy network (GRU encoder + policy head + reward head) and its checkpoints."""

from core.model.config import BLOCKED_LOGIT, ConfigError, RiverNetConfig
from core.model.river_net import (
    PolicyStep,
    RiverNet,
    canonical_actions,
    encode_prev_actions,
)

__all__ = [
    "BLOCKED_LOGIT",
    "ConfigError",
    "PolicyStep",
    "RiverNet",
    "RiverNetConfig",
    "canonical_actions",
    "encode_prev_actions",
]
