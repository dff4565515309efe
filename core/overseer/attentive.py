"""An attentive scripted overseer: a model of a human who also corrects mediocre proposals.

The conservative ``ScriptedOverseer`` overrides only clear danger and clear waste (about
4 % of the steps on the protocol's rivers; the paper's human overrode 17 %). This model
keeps every rule of that one and adds one: when the proposal is safe and no waste pattern
is seen, it still scores the proposal against the best first action of its search and
overrides when the proposal's score is below the best by more than ``margin``. The scores
are the search's own (new segments + downstream progress in segment lengths + safety
margin in [0, 1], best over held continuations), so ``margin = 1.0`` reads "the proposal
loses at least one segment's worth of progress over the search horizon". The margin is
fixed a priori at 1.0, not tuned to produce any ranking or intervention rate. Mistakes
(``mistake_rate``) and every random draw are the parent's, from the same seeded stream.
"""

from __future__ import annotations

from collections.abc import Sequence

from core.actions import Action, effective_action
from core.buffer import HitlStep
from core.overseer.lookahead import Lookahead
from core.overseer.scripted import OverseerConfig, OverseerConfigError, ScriptedOverseer
from core.sim import RiverEnv

DEFAULT_ATTENTIVE_MARGIN = 1.0


class AttentiveOverseer(ScriptedOverseer):
    """``ScriptedOverseer`` that also overrides proposals clearly worse than its best."""

    def __init__(
        self,
        config: OverseerConfig | None = None,
        seed: int = 0,
        *,
        margin: float = DEFAULT_ATTENTIVE_MARGIN,
        record_labels: bool = False,
    ) -> None:
        super().__init__(config, seed, record_labels=record_labels)
        if not margin > 0:
            raise OverseerConfigError(f"margin must be > 0, got {margin!r}")
        self.margin = float(margin)

    def _assess(
        self,
        env: RiverEnv,
        model: Lookahead,
        proposal: Action,
        history: Sequence[HitlStep],
        idle_steps: int,
    ) -> tuple[bool, str, Action | None]:
        need, reason, best = super()._assess(env, model, proposal, history, idle_steps)
        if need or reason.startswith("unsafe"):
            return need, reason, best
        best, scores = self._search(env, model)
        eff = effective_action(proposal, env.config.switches)
        gap = scores[best] - scores[eff]
        if eff != effective_action(best, env.config.switches) and gap > self.margin:
            return True, f"worse:{gap:.2f}", best
        return need, reason, None
