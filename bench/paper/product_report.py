"""The product protocol's section of report.md (held-out ICs first, training ICs beside)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from bench.paper.motion_recall import recall_section
from bench.paper.product import variant_meaning
from bench.paper.product_endings import endings_table

ARM_NAMES = {
    "off": "interventions only",
    "Q1": "+ Q1 (random)",
    "Q2": "+ Q2 (entropy)",
    "Q3": "+ Q3 (uncertain x novel)",
}


def _iv(d: Mapping[str, Any] | None) -> str:
    if not d:
        return "-"
    lo, hi = d["ci95"]
    return f"{d['mean']:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def _arm_rows(group: Mapping[str, Any], with_q1: bool) -> list[str]:
    budgets = sorted(group["arms"][next(iter(group["arms"]))], key=int)
    head = "| arm | labels | held-out mean | x novice | vs novice (paired t) |"
    head += " vs Q1 (paired t) |" if with_q1 else ""
    head += " training mean | x novice | vs novice (paired t) |"
    head += " vs Q1 (paired t) |" if with_q1 else ""
    sep = "|" + "---|" * (head.count("|") - 1)
    lines = [head, sep]
    for arm, table in group["arms"].items():
        for b in budgets:
            row = table[b]
            cells = [
                f"{ARM_NAMES.get(arm, arm)} @ {b}",
                f"{min(row['labels'])}-{max(row['labels'])}",
            ]
            for where in ("heldout", "final"):
                c = row[where]
                ratio = f"{c['ratio_to_novice']:.2f}x" if c["ratio_to_novice"] is not None else "-"
                cells += [f"{c['mean']:.2f}", ratio, _iv(c["versus_novice"])]
                if with_q1:
                    cells.append(_iv(c.get("versus_Q1")) if arm != "Q1" else "(control)")
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def _agreement(agreement: Mapping[str, Any] | None) -> list[str]:
    """How often the policy of the moment already proposed what the overseer demonstrated."""
    if not agreement:
        return []
    lines = [
        "",
        "Answered queries on which the hidden proposal flew the overseer's own motion "
        "(the policy of the moment as sampled; mean over seeds):",
        "",
    ]
    for arm, a in agreement.items():
        lines.append(
            f"- {ARM_NAMES.get(arm, arm)}: {100 * a['first']:.0f} % in the first HITL episode "
            f"that asked, {100 * a['last']:.0f} % in the last"
        )
    return lines


def _ceilings(group: Mapping[str, Any]) -> list[str]:
    lines = ["| ceiling | held-out mean | training mean |", "|---|---|---|"]
    nov = group["novice"]
    lines.append(f"| novice | {nov['heldout']['mean']:.2f} | {nov['final']['mean']:.2f} |")
    oa = group.get("overseer_alone")
    if oa:
        lines.append(
            f"| overseer alone | {oa['heldout']['mean']:.2f} | {oa['final']['mean']:.2f} |"
        )
    for b, row in sorted((group.get("bc_random") or {}).items(), key=lambda kv: int(kv[0])):
        lines.append(
            f"| BC on {b} random labels ({row['heldout']['draws']} nested draws per seed) | "
            f"{row['heldout']['mean']:.2f} | {row['final']['mean']:.2f} |"
        )
    return lines


def _episodes(product: Mapping[str, Any]) -> str:
    """The groups' episode count per IC (each group has one; shown per group if they differ)."""
    counts = {g: product[g].get("episodes") for g in ("further", "reported") if product.get(g)}
    if len(set(counts.values())) == 1:
        return str(next(iter(counts.values())))
    return ", ".join(f"{v} ({g} seeds)" for g, v in counts.items()) or "?"


def _eval_noise(noise: Mapping[str, Any] | None) -> list[str]:
    """Where the evaluation's episode count per IC comes from (empty without a record)."""
    if not noise:
        return []
    comp = noise["components"]

    def factor(ics: str, k: str) -> str:
        f = comp[ics]["inflation"][k]
        return "-" if f is None else f"{f:.2f}"

    factors = "; ".join(
        f"{k}: {factor('final', k)} / {factor('heldout', k)}"
        for k in sorted(comp["final"]["inflation"], key=int)
    )
    check = noise["check"]
    verdict = "matches" if check["matches"] else "does not match"
    swept = check.get("sweep_eval_episodes")
    flown = f"this run flies {check['eval_episodes']}"
    if swept is not None:
        flown += f" and the product sweep flew {swept}"
    return [
        "",
        f"Episodes per IC: chosen on the reserved seeds {noise['seeds']} by "
        f"`bench.paper.eval_noise` (the product default and the novice, "
        f"{noise['episodes']} sampled episodes per IC). How much sampling noise inflates the "
        "spread over seeds of the per-seed difference to the novice, training / held-out "
        f"ICs, by episodes per IC: {factors}. The fewest episodes within "
        f"{round(100 * (noise['tolerance'] - 1))} % of the seeds' own spread: "
        f"**{noise['choice']}**; {flown}: {verdict}.",
    ]


def _ablations(sw: Mapping[str, Any]) -> list[str]:
    """The sweep's learner variants against the default at the largest budget."""
    top = str(max(int(b) for b in sw["budgets"]))
    lines = [
        f"The default learner against each variant at {top} labels (variant minus default, "
        "paired t over the reserved seeds; the default stays unless a variant's interval "
        "lies above zero):",
        "",
    ]
    for arm, rows in sw["table"].items():
        rule, _, variant = arm.partition("+")
        if rule != "Q1" or not variant or top not in rows:
            continue
        what = variant_meaning(variant)
        lines.append(f"- {what} (`{variant}`): {_iv(rows[top].get('versus_Q1'))}")
    return lines


def _label_scaling(ls: Mapping[str, Any] | None) -> list[str]:
    """Would more labels help? The control arm flown on to a larger budget."""
    if not ls:
        return []
    vs = ls["versus_base"]
    if vs["ci95"][0] > 0:
        verdict = "more labels help the default"
    elif vs["ci95"][1] < 0:
        verdict = "more labels make the default worse"
    else:
        verdict = "more labels do not measurably help: the label budget is not what limits it"
    return [
        "",
        f"Label scaling: the default (Q1) flown on to {ls['budget']} labels scores "
        f"{ls['mean']:.2f} against {ls['base_mean']:.2f} at {ls['base_budget']} "
        f"({_iv(vs)}, paired t over the reserved seeds): {verdict}.",
    ]


def render_product(product: Mapping[str, Any] | None) -> str:
    """The Markdown section (empty when the product protocol did not run)."""
    if not product:
        return ""
    d = product["default"]
    out = [
        "",
        "## Product protocol: queries at equal label budgets (issue 19)",
        "",
        f"Product default: **{d['method']}** with query rule **{d['query_rule']}**, label budget "
        f"{d['label_budget']} per seed, minimum gap {d['min_gap']}. A label is an intervention "
        "or an answered query. Each arm flies HITL episodes with the policy of the moment "
        "(retrained after every episode) until its largest budget; the checkpoint at budget n "
        "is retrained on the buffer cut right after its n-th label. Evaluations: "
        f"{_episodes(product)} sampled episode(s) per IC for every arm, ceiling and the "
        "novice (the same seeded streams; a group never mixes counts). "
        "Intervals: paired t over seeds of per-seed means over five ICs.",
        *_eval_noise(product.get("eval_noise")),
        "",
        "### Acceptance",
        "",
    ]
    for a in product["acceptance"]:
        out.append(f"- **{a['verdict']}** - {a['criterion']}: {a['evidence']}")
    for group, title in (
        ("further", "Further seeds (no choice used them)"),
        ("reported", "Reported seeds"),
    ):
        g = product.get(group)
        if not g:
            continue
        out += [
            "",
            f"### {title}: {g['seeds']}",
            "",
            "Held-out ICs first, training ICs beside them.",
            "",
        ]
        out += _arm_rows(g, with_q1="Q1" in g["arms"] and len(g["arms"]) > 1)
        out += _agreement(g.get("query_agreement"))
        out += ["", "Ceilings and floors on the same ICs:", "", *_ceilings(g)]
        if g.get("endings"):
            e = g["endings"]
            out += [
                "",
                "How the evaluation flights end (share of episodes, pooled over the seeds; "
                f"the default is its checkpoint at the {e['budget']}-label budget, "
                f"{e['rule']} queries):",
                "",
                *endings_table(e),
            ]
        else:
            out += [
                "",
                "(These records do not say how the flights ended: a run from before "
                "the counts were kept.)",
            ]
    out += recall_section(product.get("motion_recall"))
    sw = product.get("sweep")
    if sw:
        out += ["", f"### The product sweep (reserved seeds {sw['seeds']})", ""]
        out.append(f"Rule of choice: {sw['rule_of_choice']}. Choice: `{sw['choice']}`.")
        out += [
            "",
            "| arm | budget | mean (train+held-out) | vs Q1 (paired t) | vs novice (paired t) |",
            "|---|---|---|---|---|",
        ]
        for arm, rows in sw["table"].items():
            for b, r in sorted(rows.items(), key=lambda kv: int(kv[0])):
                vs_q1, vs_nov = _iv(r.get("versus_Q1")), _iv(r["versus_novice"])
                out.append(f"| {arm} | {b} | {r['mean']:.2f} | {vs_q1} | {vs_nov} |")
        out += ["", *_ablations(sw)]
        out += _label_scaling(sw.get("label_scaling"))
        check = product["choice_check"]
        out += ["", f"Constants equal the recorded choice: **{check['matches']}**."]
    return "\n".join(out) + "\n"
