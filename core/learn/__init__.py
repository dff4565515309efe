"""HITL learning: the methods' losses, Algorithm 1's retraining loop, the product default."""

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
    spar_ha_loss,
    spar_p_loss,
    spar_r_loss,
    standardise_per_episode,
)
from core.learn.methods import Method, UnknownMethodError
from core.learn.product_default import (
    PRODUCT_DEFAULT_METHOD,
    product_default,
    product_default_config,
    product_default_record,
)
from core.learn.retrain import retrain
from core.learn.retrain_types import (
    EpochReport,
    RetrainConfig,
    RetrainConfigError,
    RetrainDivergedError,
    RetrainStats,
)

__all__ = [
    "PRODUCT_DEFAULT_METHOD",
    "EmptyBufferError",
    "EpochReport",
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
    "product_default",
    "product_default_config",
    "product_default_record",
    "retrain",
    "reward_to_go",
    "spar_d_loss",
    "spar_h_loss",
    "spar_ha_loss",
    "spar_p_loss",
    "spar_r_loss",
    "standardise_per_episode",
]
