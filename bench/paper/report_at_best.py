"""The report's section on the paper's methods at their best swept update budget."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

_VERDICTS = ("holds", "does not hold", "inconclusive")


def _f(x: float) -> str:
    return f"{x:.2f}"


def _ci(ci: Sequence[float]) -> str:
    return f"[{_f(ci[0])}, {_f(ci[1])}]"


def _counts(claims: Sequence[Mapping[str, Any]]) -> str:
    tested = [c for c in claims if c["verdict"] != "not tested"]
    n = {v: sum(c["verdict"] == v for c in tested) for v in _VERDICTS}
    return (
        f"of {len(tested)} tested, {n['holds']} hold, {n['does not hold']} do not hold, "
        f"{n['inconclusive']} are inconclusive"
    )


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
                f"{_f(lit[m]['mean'])} {_ci(lit[m]['ci95'])}",
                str(rank_lit[m]),
                "literal" if b["literal"] else b["label"],
                f"{_f(best[m]['mean'])} {_ci(best[m]['ci95'])}",
                str(rank_best[m]),
                "same run" if b["literal"] else f"{_f(d['mean'])} {_ci(d['ci95'])} {d['verdict']}",
                f"{_f(ab['heldout'][m]['mean'])} {_ci(ab['heldout'][m]['ci95'])}",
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
    out += _table(header, rows)
    out += [
        "",
        "Ranking at the literal budget: " + ", ".join(ab["ranking_literal"]) + "; at the best "
        "swept budgets: " + ", ".join(ab["ranking"]) + ". The paper's ranking claims at the "
        f"literal budget: {_counts(ab['claims_literal'])}; at the best budgets: "
        f"{_counts(ab['claims'])}.",
        "",
    ]
    out += [
        f"- at best budgets, {c['claim']}: **{c['verdict']}**. {c['evidence']}."
        for c in ab["claims"]
    ]
    return [*out, ""]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]
