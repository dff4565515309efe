"""The report's section on the paper's methods at their best swept update budget."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from bench.paper.markdown import ci, count_verdicts, num, table


def section_at_best(results: Mapping[str, Any]) -> list[str]:
    """Each paper method at its literal budget and at its best swept one, side by side,
    with the ranking and the ranking claims at each (one overseer model's view)."""
    ab = results.get("at_best")
    if not ab:
        return []
    lit, best = results["final"], ab["final"]
    rank_lit = {m: i + 1 for i, m in enumerate(ab["ranking_literal"])}
    rank_best = {m: i + 1 for i, m in enumerate(ab["ranking"])}
    retrain = results["config"].get("retrain") or {}
    literal = (
        f"{retrain.get('epochs', 10) * retrain.get('steps_per_epoch', 1)} gradient steps per "
        f"retrain at lr {retrain.get('lr', 3e-4):g}"
    )
    out = [
        "### The paper's methods at their best swept update budget",
        "",
        f"Each paper method at its literal budget ({literal}, the setup table's) and at the "
        "grid point where its mean final reward on the reserved seeds was highest "
        "(sweep.json; the product default was given its own budget the same way), on the "
        "same seeds, ICs and streams. `best - literal`: the paired t CI95 of the per-seed "
        "difference. A method whose best point is its literal budget is the same run.",
        "",
    ]
    rows = []
    for m in ab["ranking"]:
        b = ab["budgets"][m]
        d = ab["versus_literal"][m]
        rows.append(
            [
                m,
                f"{num(lit[m]['mean'])} {ci(lit[m]['ci95'])}",
                str(rank_lit[m]),
                "literal" if b["literal"] else b["label"],
                f"{num(best[m]['mean'])} {ci(best[m]['ci95'])}",
                str(rank_best[m]),
                "same run" if b["literal"] else f"{num(d['mean'])} {ci(d['ci95'])} {d['verdict']}",
                f"{num(ab['heldout'][m]['mean'])} {ci(ab['heldout'][m]['ci95'])}",
            ]
        )
    header = [
        "Method",
        "literal budget (CI95)",
        "rank",
        "best swept budget",
        "at best (CI95)",
        "rank",
        "best - literal (paired)",
        "held-out at best",
    ]
    out += table(header, rows)
    out += [
        "",
        "Ranking at the literal budget: " + ", ".join(ab["ranking_literal"]) + "; at the best "
        "swept budgets: " + ", ".join(ab["ranking"]) + ". The paper's ranking claims at the "
        f"literal budget: {count_verdicts(ab['claims_literal'])}; at the best budgets: "
        f"{count_verdicts(ab['claims'])}.",
        "",
    ]
    out += [
        f"- at best budgets, {c['claim']}: **{c['verdict']}**. {c['evidence']}."
        for c in ab["claims"]
    ]
    return [*out, ""]
