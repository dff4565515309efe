"""HITL learning: the seven methods' losses and Algorithm 1's retraining loop."""

from core.learn.batch import EmptyBufferError, HitlBatch, build_batch
from core.learn.losses import (
    categorical_kl,
    coach_feedback,
    coach_loss,
    focops_gate,
    focops_loss,
    hg_dagger_loss,
    iwr_loss,
    iwr_weights,
    masked_mean,
    reward_to_go,
    spar_d_loss,
    spar_h_loss,
    spar_p_loss,
    spar_r_loss,
    standardise_per_episode,
)
from core.learn.methods import Method, UnknownMethodError
from core.learn.retrain import (
    RetrainConfig,
    RetrainConfigError,
    RetrainDivergedError,
    RetrainStats,
    retrain,
)

__all__ = [
    "EmptyBufferError",
    "HitlBatch",
    "Method",
    "RetrainConfig",
    "RetrainConfigError",
    "RetrainDivergedError",
    "RetrainStats",
    "UnknownMethodError",
    "build_batch",
    "categorical_kl",
    "coach_feedback",
    "coach_loss",
    "focops_gate",
    "focops_loss",
    "hg_dagger_loss",
    "iwr_loss",
    "iwr_weights",
    "masked_mean",
    "retrain",
    "reward_to_go",
    "spar_d_loss",
    "spar_h_loss",
    "spar_p_loss",
    "spar_r_loss",
    "standardise_per_episode",
]
