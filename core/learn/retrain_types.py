"""What a retrain takes and gives: hyperparameters, stats, per-epoch reports, errors.

``RetrainConfig`` holds the authors' defaults (ARCHITECTURE.md) and checks their ranges;
``RetrainStats`` is what one ``core.learn.retrain.retrain`` call did, stored in the new
checkpoint's metrics; ``EpochReport`` is what a worker shows as progress after each epoch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any


class RetrainConfigError(ValueError):
    """A retraining hyperparameter out of its range."""


class RetrainDivergedError(ValueError):
    """A loss became NaN or infinite; no weights are returned."""


@dataclass(frozen=True)
class RetrainConfig:
    """Hyperparameters (the authors' defaults, ARCHITECTURE.md); all overridable."""

    alpha: float = 1.0  # weight of FOCOPS in SPAR-H
    beta: float = 1.0  # DPO inverse temperature (SPAR-D)
    gamma: float = 0.99  # discount of the K-step reward-to-go
    eta: float = 0.05  # FOCOPS KL threshold
    lam: float = 1.5  # FOCOPS greediness lambda
    epochs: int = 10  # E
    k: int = 5  # K
    lr: float = 3e-4  # Adam, one optimiser per head
    zeta: float = 0.1  # COACH weak positive on approved steps
    batch_mean_gate: bool = False  # True: the authors' code (gate on the batch-mean KL)
    steps_per_epoch: int = 1  # full-batch gradient steps per epoch (authors: 1)
    eps: float = 1e-8  # advantage standardisation
    coach_use_labels: bool = True  # a recorded nonzero label f_t overrides the derived one
    # SPAR-HA only: share of the intervened steps held out for early stopping, and how
    # many epochs without a better held-out score end the retrain.
    holdout_fraction: float = 0.2
    patience: int = 3
    # SPAR-Q only (``core.learn.spar_q``): the preference and anchor weights c_p, c_a,
    # the most labels and approved steps sampled into the minibatch, the FOCOPS ablation
    # switch, and whether each step's left-right mirror image is learned too
    # (``core.learn.mirror``; off here so that a stored config without it means what it did).
    q_pref_weight: float = 1.0
    q_anchor_weight: float = 0.1
    q_max_labels: int = 512
    q_max_approvals: int = 256
    q_focops: bool = False
    q_mirror: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise RetrainConfigError(
                f"holdout_fraction must be in [0, 1), got {self.holdout_fraction!r}"
            )
        for name in (
            "epochs",
            "k",
            "steps_per_epoch",
            "patience",
            "q_max_labels",
            "q_max_approvals",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise RetrainConfigError(f"{name} must be an int >= 1, got {v!r}")
        for name in ("beta", "eta", "lam", "lr", "eps"):
            if not getattr(self, name) > 0:
                raise RetrainConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.gamma <= 1:
            raise RetrainConfigError(f"gamma must be in [0, 1], got {self.gamma!r}")
        for name in ("q_pref_weight", "q_anchor_weight"):
            if not getattr(self, name) >= 0:
                raise RetrainConfigError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.alpha < 0:
            raise RetrainConfigError(f"alpha must be >= 0, got {self.alpha!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, stored as the checkpoint's hyperparameters."""
        return asdict(self)


@dataclass
class RetrainStats:
    """What one retrain did; accuracies are over D_pref (None when it is empty)."""

    method: str
    loss_per_epoch: list[float] = field(default_factory=list)  # policy + reward loss
    policy_loss_per_epoch: list[float] = field(default_factory=list)
    reward_loss_per_epoch: list[float] = field(default_factory=list)
    kl: float = 0.0  # final mean KL(pi || pi_theta0) over valid steps
    gate_acceptance: float | None = None  # share of FOCOPS steps with the gate open
    reward_pref_acc_before: float | None = None  # P(R(s,a^h) > R(s,a^a)) on D_pref
    reward_pref_acc_after: float | None = None
    policy_pref_acc_before: float | None = None  # P(log pi(a^h) > log pi(a^a)) on D_pref
    policy_pref_acc_after: float | None = None
    n_episodes: int = 0
    n_steps: int = 0
    n_interventions: int = 0
    n_preferences: int = 0
    # Answered queries in the buffer (labels besides the interventions); the product
    # default learns from them, the paper's seven methods do not read them.
    n_demonstrations: int = 0
    noop_reason: str | None = None
    skipped_terms: list[str] = field(default_factory=list)
    # SPAR-HA's early stopping: held-out intervened steps, -log pi(a^h|s) on them before
    # and at the kept epoch, and which epoch was kept (0 = the incoming weights).
    holdout_steps: int = 0
    holdout_nll_before: float | None = None
    holdout_nll_kept: float | None = None
    kept_epoch: int | None = None
    # SPAR-Q's bounded cost: gradient steps taken and the steps in its minibatch.
    gradient_steps: int = 0
    minibatch_steps: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


@dataclass(frozen=True)
class EpochReport:
    """Where a retrain stands after one epoch (what a worker shows as progress)."""

    epoch: int  # 1-based, epochs done so far
    epochs: int  # E, the most this retrain will run (early stopping may end it sooner)
    loss: float  # policy + reward loss of the epoch
    policy_loss: float
    reward_loss: float
    kl: float  # mean KL(pi || pi_theta0) over valid steps after the epoch
    gate_acceptance: float | None  # share of FOCOPS steps with the gate open, this epoch

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return asdict(self)


# Called after every epoch; it may raise to stop the retrain (a cancelled job does).
EpochCallback = Callable[[EpochReport], None]
