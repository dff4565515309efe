"""How the product protocol's evaluation flights end: the default, the novice, the overseer.

A mean reward says how far a policy flies; it does not say why it stops. Each evaluation
flight ends one way (``core.end_reasons.EndReason``: a safety ending such as leaving the
altitude band, Idle, Success, or the step limit), and the protocol counts them per IC set
(``bench.paper.solo_flights.EndTally``). This module pools those counts over a group's
seeds into shares of episodes for the product default at its label budget, the novice
and the overseer flying alone, and names, per IC set, the failure ending (any but Success
and MaxStepReached) whose share the default exceeds the overseer's by most: where the
learned policy still fails where the overseer it learns from does not. Beside them, the
motions asked for by the labels that checkpoint learned from (cut at its budget, as its
retrain was): an ending the labels hardly ever address (a drift the overseer lets through
until the limit) is one more labels of the same kind will not teach. Pooled shares
describe; they are not a verdict, so no interval.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from core.end_reasons import EndReason

WHERE = ("heldout", "final")
WHO = ("default", "novice", "overseer_alone")
# Endings that are not failures: the river flown to its end, or the step limit reached.
NOT_FAILURES = frozenset({EndReason.SUCCESS.value, EndReason.MAX_STEP_REACHED.value})


def _pooled(tallies: Sequence[Mapping[str, int]]) -> dict[str, Any]:
    total: Counter[str] = Counter()
    for t in tallies:
        total.update({k: int(v) for k, v in t.items()})
    n = sum(total.values())
    return {"episodes": n, "share": {k: v / n for k, v in sorted(total.items())} if n else {}}


def endings_view(
    recs: Sequence[Mapping[str, Any]],
    rule: str,
    budget: int,
    alone_ends: Mapping[int, Mapping[str, Mapping[str, int]]],
) -> dict[str, Any] | None:
    """Per IC set (held-out, training): the pooled share of episodes ending each way for
    the default arm ``rule`` at ``budget``, the novice and the overseer alone, the failure
    ending the default exceeds the overseer on by most, and the motions its labels asked
    for (pooled over the seeds' checkpoints at ``budget``). None when a record lacks the
    counts (a run from before they were kept) or the arm or budget is not in the records."""
    default, novice, alone, asked = [], [], [], []
    for r in recs:
        cell = ((r.get("arms") or {}).get(rule) or {}).get("budgets", {}).get(str(budget))
        oa = alone_ends.get(int(r["seed"]))
        if not cell or "end_reasons" not in cell or "end_reasons" not in r["novice"] or not oa:
            return None
        default.append(cell["end_reasons"])
        novice.append(r["novice"]["end_reasons"])
        alone.append(oa)
        asked.append(cell.get("label_motions") or {})
    motions = _pooled(asked)
    out: dict[str, Any] = {
        "rule": rule,
        "budget": budget,
        "label_motions": {"labels": motions["episodes"], "share": motions["share"]},
    }
    for where in WHERE:
        view: dict[str, Any] = {
            who: _pooled([t[where] for t in tallies])
            for who, tallies in zip(WHO, (default, novice, alone), strict=True)
        }
        d, o = view["default"]["share"], view["overseer_alone"]["share"]
        excess = {k: d[k] - o.get(k, 0.0) for k in d if k not in NOT_FAILURES}
        worst = max(excess, key=lambda k: (excess[k], k)) if excess else None
        view["largest_excess"] = (
            {"reason": worst, "default": d[worst], "overseer_alone": o.get(worst, 0.0)}
            if worst is not None and excess[worst] > 0
            else None
        )
        out[where] = view
    return out


def endings_table(view: Mapping[str, Any] | None) -> list[str]:
    """Markdown: one row per ending, the share of each policy's episodes per IC set, and
    the ending the default exceeds the overseer on by most (empty without counts)."""
    if not view:
        return []
    reasons = sorted({k for w in WHERE for who in WHO for k in view[w][who]["share"]})
    head = "| ending | " + " | ".join(
        f"{who} {label}"
        for label, w in (("held-out", "heldout"), ("training", "final"))
        for who in ("default", "novice", "overseer")
    )
    lines = [head + " |", "|---|" + "---|" * 6]
    for k in reasons:
        cells = [f"{100 * view[w][who]['share'].get(k, 0.0):.0f} %" for w in WHERE for who in WHO]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    n = [view[w][who]["episodes"] for w in WHERE for who in WHO]
    lines.append("| (episodes) | " + " | ".join(str(v) for v in n) + " |")
    lines.append("")
    for label, w in (("held-out", "heldout"), ("training", "final")):
        ex = view[w]["largest_excess"]
        if ex is None:
            lines.append(
                f"- {label} ICs: no failure ending is more common for the default than for "
                "the overseer alone"
            )
        else:
            lines.append(
                f"- {label} ICs: the failure the default meets most often beyond the overseer "
                f"alone is **{ex['reason']}**, {100 * ex['default']:.0f} % of its episodes "
                f"against {100 * ex['overseer_alone']:.0f} %"
            )
    asked = view["label_motions"]
    if asked["labels"]:
        shares = sorted(asked["share"].items(), key=lambda kv: (-kv[1], kv[0]))
        lines.append(
            f"- the motions asked for by the {asked['labels']} labels these checkpoints learned "
            "from (pooled over the seeds): " + "; ".join(f"{m} {100 * v:.0f} %" for m, v in shares)
        )
    return lines
