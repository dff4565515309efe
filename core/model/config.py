"""RiverNet's configuration: one frozen dataclass, recorded in full in every checkpoint."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from core.actions import N_BRANCHES, N_CHOICES, ActionSwitches
from core.buffer import OBS_BITS

# Logit given to a choice the switches forbid: large and finite, so softmax gives it an
# exact 0 in float32 while KL terms (0 * finite) and gradients stay NaN-free.
BLOCKED_LOGIT = -1.0e4


class ConfigError(ValueError):
    """A RiverNet configuration that is invalid or cannot be rebuilt from a record."""


@dataclass(frozen=True)
class RiverNetConfig:
    """Sizes of the GRU encoder and the two heads, plus the action switches in force.

    Defaults are the authors' (ARCHITECTURE.md): GRU(256 + 4 -> 64), policy MLP 64-64 ->
    4x3 logits, reward MLP (64 + 12) -> 64 -> 1.
    """

    obs_dim: int = OBS_BITS
    n_branches: int = N_BRANCHES
    n_choices: int = N_CHOICES
    latent_dim: int = 64
    policy_hidden: int = 64
    reward_hidden: int = 64
    switches: ActionSwitches = field(default_factory=ActionSwitches)

    def __post_init__(self) -> None:
        for f in ("obs_dim", "latent_dim", "policy_hidden", "reward_hidden"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ConfigError(f"{f} must be a positive int, got {v!r}")
        # The action space is a shared contract (core/actions.py): the net cannot change it.
        if (self.n_branches, self.n_choices) != (N_BRANCHES, N_CHOICES):
            raise ConfigError(
                f"the action space is MultiDiscrete([{N_CHOICES}]*{N_BRANCHES}); got "
                f"n_branches={self.n_branches}, n_choices={self.n_choices}"
            )
        if not isinstance(self.switches, ActionSwitches):
            raise ConfigError(f"switches must be ActionSwitches, got {type(self.switches)}")

    @property
    def action_dim(self) -> int:
        """Width of the one-hot action code fed to the reward head (4 x 3 = 12)."""
        return self.n_branches * self.n_choices

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record of every field (switches nested)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RiverNetConfig:
        """Rebuild from ``to_dict`` output; unknown or missing fields are an error."""
        if not isinstance(d, dict):
            raise ConfigError(f"a config record is a dict, got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        unknown, missing = set(d) - names, names - set(d)
        if unknown or missing:
            raise ConfigError(
                f"config record does not match RiverNetConfig: unknown {sorted(unknown)}, "
                f"missing {sorted(missing)}"
            )
        sw = d["switches"]
        if not isinstance(sw, dict) or set(sw) != {f.name for f in fields(ActionSwitches)}:
            raise ConfigError(f"switches record must hold exactly the ActionSwitches fields: {sw}")
        return cls(**{**d, "switches": ActionSwitches(**sw)})
