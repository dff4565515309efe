"""What results.json records of how the paper protocol was run: the notes a reader needs
beside the figures, the paper's reference numbers and how every interval is computed."""

from __future__ import annotations

from typing import Any

NOTES = [
    "Evaluation flies the plain policy without the overseer. The paper does not say "
    "whether evaluation samples or takes the greedy action; we sample (default "
    "`--eval-policy sample`), from seeded generators per (seed, IC, repeat) that are the "
    "same for every method and the novice, so differences come from the weights only.",
    "The paper flies one evaluation episode per (checkpoint, IC); we average "
    "`eval_episodes` sampled episodes (see settings) so that one sampling draw does not "
    "decide a comparison. The same number for every method and the novice.",
    "Seeds: seed s flies river 100 + s of the evaluation range (the novice was pretrained "
    "on the disjoint training range); its five ICs, HITL sampling and evaluation streams "
    "are derived from s by a stable hash. The online scenario flies river 600 + s.",
    "Cp_i is retrained from Cp_{i-1} (the novice for Cp0) on the cumulative buffer of "
    "episodes 0..i; the paper's seven methods share the `retrain` config of the setup "
    "table, the product default keeps its own (`product_default`).",
    "Episode and sortie limits are the environment's (MaxStepReached at `max_steps`, "
    "Idle after 40 steps without a new segment).",
    "The online scenario's 'long river' is a 600 m medium-preset river, more than one "
    "battery-limited sortie (`sortie_steps` steps of at most 1 m) can cover; the sorties "
    "start at five evenly spaced points along its first 85 %, so consecutive sorties fly "
    "consecutive stretches, as the field sorties flew consecutive stretches of the Wabash.",
    "Beyond the paper's two evaluations, the held-out ICs, the sample-efficiency cuts "
    "and the behaviour-cloning ceilings average `extra_eval_episodes` sampled episodes per "
    "IC (see settings), the first of the same seeded streams; the overseer alone is "
    "deterministic and flies one episode per IC. The product protocol flies its own count "
    "for every arm, ceiling and the novice (`ProductSettings.eval_episodes`, chosen on the "
    "reserved seeds by `bench.paper.eval_noise`).",
    "The attentive overseer model overrides a safe proposal whose search score is more "
    "than one segment's worth below its best action (`core/overseer/attentive.py`); the "
    "margin was fixed before any run, not tuned.",
    "A retrain whose loss turns non-finite keeps the incoming weights (the product's "
    "validation gate would refuse the candidate); the report counts such retrains.",
]


# Numbers of the paper that the report compares against, with where they come from.
PAPER_REFERENCE: dict[str, Any] = {
    "field_second_half_rate_below": 0.23,
    "field_second_half_rate_source": "paper, Results, field experiment: the moving-average "
    "intervention rate stays below 0.23 in the second half of the flight",
}


# How every interval of the report is computed (bench.paper.stats), recorded with it.
INTERVALS = "Student t 95 %: one-sample on a mean over seeds, paired on per-seed differences"
