"""The paper's methods at their best swept update budget, beside their literal one.

The paper's methods share the setup table's budget (10 gradient steps per retrain); the
product default was given its own, chosen by the sweep. So that a ranking is not a
budget effect, the protocol also runs each paper method at the grid point the sweep on
the reserved seeds found best for it (``config.best_budgets``, from sweep.json), and
this module summarises those runs like the literal ones: final reward, held-out ICs,
the ranking, the ranking claims, each method's paired gain over its literal budget.

A method whose best point is its literal budget is not rerun: the same config, seed and
streams give the same checkpoints, so its literal record is its record at best.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.paper.claims import claims
from bench.paper.evaluations import (
    PAPER_METHODS,
    AnalysisError,
    diff_record,
    final,
    heldout,
    paired,
    per_checkpoint,
    ranking,
    versus_novice,
)


def _at_best_records(
    seeds: Sequence[Mapping[str, Any]], methods: Sequence[str], budgets: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The seed records with each method's result replaced by its run at best."""
    out = []
    for rec in seeds:
        runs = rec.get("methods_at_best") or {}
        per_method = {}
        for m in methods:
            if budgets[m]["literal"]:
                per_method[m] = rec["methods"][m]
            elif m in runs:
                per_method[m] = runs[m]
            else:
                raise AnalysisError(
                    f"seed {rec['seed']}: {m}'s best budget ({budgets[m]['label']}) differs "
                    "from its literal one, but no run at it was recorded"
                )
        out.append({**rec, "methods": per_method})
    return out


def at_best(
    seeds: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    literal_final: Mapping[str, Any],
    literal_ckpt: Mapping[str, Any],
    budgets: Mapping[str, Any] | None,
) -> dict[str, Any] | None:
    """The paper's methods (of ``methods``) at their best budget beside the literal one;
    None without best budgets (no sweep.json) or without a paper method."""
    if not budgets:
        return None
    names = [m for m in methods if m in PAPER_METHODS and m in budgets]
    if not names:
        return None
    recs = _at_best_records(seeds, names, budgets)
    fin = final(recs, names)
    ckpt = per_checkpoint(recs, names)
    return {
        "methods": names,
        "budgets": {m: dict(budgets[m]) for m in names},
        "final": fin,
        "heldout": heldout(recs, names),
        "ranking": ranking(fin, names),
        "ranking_literal": ranking(literal_final, names),
        "versus_novice": versus_novice(fin, names, "at_best"),
        "versus_literal": {
            m: diff_record(paired(fin[m], literal_final[m], "at best vs literal", m)) for m in names
        },
        "claims": claims(fin, ckpt, names),
        "claims_literal": claims(literal_final, literal_ckpt, names),
    }
