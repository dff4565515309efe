"""The report's sections on one overseer model's run of the paper protocol: the setup,
table 1, evaluations 1 and 2, the held-out ICs and ceilings, sample efficiency, the reward
estimates and the paper's claims."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.paper.figures import figure_key
from bench.paper.markdown import bold, ci, count_verdicts, figure, num, pct, table

CEILING_LABELS = {
    "overseer_alone": "overseer alone",
    "bc_frozen": "BC of the overseer, GRU frozen",
    "bc_unfrozen": "BC of the overseer, GRU unfrozen",
}


def section_config(results: Mapping[str, Any]) -> list[str]:
    cfg = results["config"]
    rows = [[k, f"`{cfg[k]}`"] for k in sorted(cfg) if k != "notes"]
    return ["## Setup", "", *table(["setting", "value"], rows), ""]


def section_table1(results: Mapping[str, Any]) -> list[str]:
    t = results["table1"]
    first, paper = t["first_seed"], t["paper"]
    out = [
        "### HITL demonstration data (the paper's table of HITL demonstration statistics)",
        "",
        f"Five HITL rollouts of the shipped novice with the {results['model']} overseer, seed "
        f"{first['seed']} (every seed collects its own data on its own river). A terminal "
        "transition caused by an unhandled safety violation is kept in the table but "
        "excluded from retraining. The paper's numbers are shown beside ours.",
        "",
    ]
    rows = []
    for ep, ref in zip(first["episodes"], paper["episodes"], strict=False):
        rows.append(
            [
                str(ep["episode"]),
                str(ep["steps"]),
                str(ep["interventions"]),
                pct(ep["intervention_rate"]),
                ep["end_reason"],
                "yes" if ep["terminal_excluded"] else "no",
                f"{ref['steps']} / {ref['interventions']} / {pct(ref['intervention_rate'])}",
            ]
        )
    o, po = first["overall"], paper["overall"]
    rows.append(
        [
            "**Overall**",
            f"**{o['steps']}**",
            f"**{o['interventions']}**",
            f"**{pct(o['intervention_rate'])}**",
            "",
            "",
            f"**{po['steps']} / {po['interventions']} / {pct(po['intervention_rate'])}**",
        ]
    )
    header = [
        "Episode",
        "Steps",
        "Interventions",
        "Intervention rate",
        "End reason",
        "Terminal excluded",
        "Paper (steps / interventions / rate)",
    ]
    out += table(header, rows)
    out += ["", "All seeds (each seed: five episodes on its own river):", ""]
    rows = [
        [str(p["seed"]), str(p["steps"]), str(p["interventions"]), pct(p["intervention_rate"])]
        for p in t["per_seed"]
    ]
    a = t["across_seeds"]
    rows.append(
        [
            "**mean ± std (CI95)**",
            f"{num(a['steps']['mean'], 1)} ± {num(a['steps']['std'], 1)} {ci(a['steps']['ci95'])}",
            f"{num(a['interventions']['mean'], 1)} ± {num(a['interventions']['std'], 1)} "
            f"{ci(a['interventions']['ci95'])}",
            f"{pct(a['intervention_rate']['mean'])} ± {pct(a['intervention_rate']['std'])}",
        ]
    )
    out += table(["Seed", "Steps", "Interventions", "Intervention rate"], rows)
    return [*out, ""]


def section_per_checkpoint(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    per = results["per_checkpoint"]
    names = ["novice", *results["methods"]]
    n_ckpt = len(per["novice"]["mean"])
    n_seeds = len(per["novice"]["reward"])
    out = [
        "### Evaluation 1: each checkpoint on the IC of the episode it was just trained on",
        "",
        f"Episodic reward of Cp_i on IC i, mean ± std over {n_seeds} seed(s); the novice "
        "row is the baseline on the same IC. Last columns: mean gain over the novice "
        "(pooled over seeds x checkpoints, CI95) and at how many checkpoints the mean "
        "beats the novice's.",
        "",
    ]
    rows = []
    for name in names:
        e = per[name]
        cells = [f"{num(e['mean'][i])} ± {num(e['std'][i])}" for i in range(n_ckpt)]
        if name == "novice":
            cells += ["", ""]
        else:
            g = e["gain_over_novice"]
            cells += [
                f"{num(g['mean'])} {ci(g['ci95'])}",
                f"{e['checkpoints_above_novice']}/{n_ckpt}",
            ]
        rows.append([name, *cells])
    header = ["Method", *[f"Cp{i}" for i in range(n_ckpt)], "Gain vs novice", "Cp > novice"]
    out += table(header, rows)
    out += figure(figures, figure_key("per_checkpoint", results["model"]), "per-checkpoint")
    return [*out, ""]


def section_final(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    fin = results["final"]
    order = results["ranking"]
    vs = results["versus_novice"]
    intervals = results["config"].get("intervals", "Student t 95 %")
    out = [
        "### Evaluation 2: the final checkpoint Cp4 on all five ICs",
        "",
        "`mean`: mean over seeds of the mean episodic reward over the five ICs; `std`: the "
        "paper's error bar (standard deviation over the five ICs), averaged over seeds; "
        "`std across seeds`: spread of the per-seed means; `CI95`: the t interval of the "
        "mean over seeds; `vs novice`: the paired per-seed difference to the novice with "
        "its paired t CI95 and the three-valued verdict on 'better than the novice' "
        f"(intervals: {intervals}). One seed gives a zero-width interval.",
        "",
    ]
    rows = []
    for name in [*order, "novice"]:
        e = fin[name]
        rank = str(order.index(name) + 1) if name in order else "baseline"
        d = vs.get(name)
        rows.append(
            [
                rank,
                name,
                num(e["mean"]),
                num(e["std"]),
                num(e["std_across_seeds"]),
                ci(e["ci95"]),
                f"{num(d['mean'])} {ci(d['ci95'])} {d['verdict']}" if d else "",
                ", ".join(num(m, 1) for m in e["per_seed_mean"]),
            ]
        )
    header = ["Rank", "Method", "mean", "std", "std across seeds", "CI95", "vs novice", "per seed"]
    out += table(header, rows)
    diverged = [
        f"{m} ({fin[m]['diverged_retrains']})" for m in order if fin[m]["diverged_retrains"]
    ]
    if diverged:
        out += [
            "",
            "Retrains whose loss became non-finite (the incoming weights were kept, as the "
            "product's validation gate would): " + ", ".join(diverged) + ".",
        ]
    out += figure(figures, figure_key("final", results["model"]), "final checkpoint")
    return [*out, ""]


def section_heldout_and_ceilings(results: Mapping[str, Any]) -> list[str]:
    ho, hv = results["heldout"], results["heldout_versus_novice"]
    fin, ceil = results.get("ceilings_baseline") or results["final"], results.get("ceilings")
    k = fin["novice"].get("episodes")
    k_ho = ho["novice"].get("episodes")
    out = [
        "### Generalisation, ceilings and floors",
        "",
        "Cp4 on the five training ICs (evaluation 2) and on five held-out ICs of a river no "
        "checkpoint saw; the novice is the floor; the ceilings are the overseer flying alone "
        "and behaviour cloning (BC) of the overseer's own best action on every step of the "
        f"same rollouts ({results['config']['settings']['bc_steps']} full-batch Adam steps at "
        f"lr {results['config']['settings']['bc_lr']}, GRU frozen, and unfrozen as an "
        "ablation). `gap closed`: (method - novice) / (ceiling - novice) on the training ICs. "
        f"Every training-IC cell averages {k if k is not None else '?'} sampled episode(s) "
        f"per IC, every held-out cell {k_ho if k_ho is not None else '?'} (the first of "
        "the same streams), so no column mixes evaluations.",
        "",
    ]
    gap = results.get("gap_closed") or {}
    rows = []
    names = ["novice", *results["methods"], *(list(ceil) if ceil else [])]
    for name in names:
        train = ceil[name] if ceil and name in ceil else fin[name]
        h = ho.get(name)
        d = hv.get(name)
        closed = [gap[c]["closed"].get(name) for c in ("bc_frozen", "overseer_alone") if c in gap]
        rows.append(
            [
                CEILING_LABELS.get(name, name),
                f"{num(train['mean'])} {ci(train['ci95'])}",
                f"{num(h['mean'])} {ci(h['ci95'])}" if h else "",
                f"{num(d['mean'])} {ci(d['ci95'])} {d['verdict']}" if d else "",
                " / ".join(pct(c) if c is not None else "n/a" for c in closed) if closed else "",
            ]
        )
    header = [
        "Controller",
        "training ICs (CI95)",
        "held-out ICs (CI95)",
        "held-out vs novice (paired)",
        "gap closed to BC frozen / overseer alone",
    ]
    return [*out, *table(header, rows), ""]


def section_sample_efficiency(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    se = results["sample_efficiency"]
    out = [
        "### Sample efficiency",
        "",
        "Each method rerun from the novice on the buffer cut right after its first n "
        "interventions (a budget at or above a seed's count is its full run); Cp4 on the five "
        "ICs, mean over seeds (interventions actually consumed in brackets). Every cell, "
        f"the full run's and the novice's included, averages {se.get('episodes', '?')} "
        "sampled episode(s) per IC: the table never mixes episode counts.",
        "",
    ]
    rows = []
    for m, cells in se["methods"].items():
        rows.append([m, *[f"{num(c['mean'])} ({num(c['interventions_used'], 0)})" for c in cells]])
    if se.get("bc_labels"):
        rows.append(
            [
                "BC of the overseer on n random steps, GRU frozen (labels)",
                *[f"{num(c['mean'])} ({num(c['labels'], 0)})" for c in se["bc_labels"]],
            ]
        )
    out += table(["Method", *[f"n = {b}" for b in se["budgets"]]], rows)
    ceil = results.get("ceilings") or {}
    out += [
        "",
        f"Floor: the novice {num((se.get('novice') or results['final']['novice'])['mean'])}; "
        "ceilings: "
        + ", ".join(f"{CEILING_LABELS[c]} {num(v['mean'])}" for c, v in ceil.items())
        + ".",
    ]
    out += figure(figures, figure_key("sample_efficiency", results["model"]), "sample efficiency")
    return [*out, ""]


def section_reward_estimates(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    est = results.get("reward_estimates")
    out = ["### The reward estimator R_phi before and after SPAR-H", ""]
    if not est:
        return [*out, "SPAR-H was not among the methods run, so these figures are absent.", ""]
    out += [
        f"R_phi of the novice against SPAR-H's Cp4 along the recorded HITL episodes of seed "
        f"{est['seed']}; s_t comes from the executed history. Mean estimate at intervened "
        "and at approved steps, and their difference (the local preference margin):",
        "",
    ]
    labels = {
        "episode0_agent": "episode 0, agent actions a^a",
        "episode4_executed": "episode 4, executed actions a^e",
        "unfitted_agent": "unfitted episode (held-out river), a^a",
        "unfitted_executed": "unfitted episode (held-out river), a^e",
    }
    labels = {k: v for k, v in labels.items() if k in est.get("series", labels)}
    rows = []
    for key, label in labels.items():
        margins = est[key]["margins"]
        if margins is None:
            rows.append([label, "(no intervened or no approved step)", "", "", ""])
            continue
        for net in ("novice", "spar_h_cp4"):
            m = margins[net]
            rows.append(
                [
                    label,
                    "novice" if net == "novice" else "SPAR-H Cp4",
                    num(m["intervened"], 3),
                    num(m["approved"], 3),
                    num(m["difference"], 3),
                ]
            )
    out += table(["Series", "Net", "mean R (intervened)", "mean R (approved)", "difference"], rows)
    out += ["", "Change of the margin (Cp4 minus novice) over all seeds:", ""]
    rows = []
    for key, label in labels.items():
        a = est["across_seeds"][key]
        ch = a["change"]
        rows.append(
            [
                label,
                f"{num(ch['mean'], 3)} {ci(ch['ci95'])}" if ch else "n/a",
                str(a["seeds_with_margins"]),
            ]
        )
    out += table(["Series", "mean change (CI95)", "seeds"], rows)
    for key in ("reward_ep0_agent", "reward_ep4_executed"):
        out += figure(figures, figure_key(key, results["model"]), key)
    return [*out, ""]


def _claim_lines(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    out = [f"- {c['claim']}: {bold(c['verdict'])}. {c['evidence']}." for c in claims]
    return [*out, "", f"In this run, {count_verdicts(claims, 'claims')}."]


def _fewer_or_more(ours: float, paper: float) -> str:
    if ours < paper:
        return "fewer"
    return "more" if ours > paper else "as many"


def section_claims(results: Mapping[str, Any]) -> list[str]:
    claims = results["claims"]
    t1 = results["table1"]
    ours = t1["across_seeds"]["intervention_rate"]["mean"]
    paper = t1["paper"]["overall"]["intervention_rate"]
    out = [
        "### Do the paper's claims hold here?",
        "",
        "Each claim is judged mechanically from paired per-seed differences (holds / does "
        "not hold / inconclusive when the CI95 spans zero); the paper's seven methods all "
        "run with the shared retrain config. Context: the "
        f"{results['model']} overseer intervened on {pct(ours)} of the HITL steps (mean "
        f"over seeds), the paper's human on {pct(paper)}, so the methods here learn from "
        f"{_fewer_or_more(ours, paper)} corrections per step than the paper's.",
        "",
        "The claims about the final ranking and the per-checkpoint evaluation:",
        "",
        *_claim_lines([c for c in claims if c["group"] == "issue"]),
        "",
        "The paper's claims about the reward estimator (its two reward-estimate figures), "
        "judged on every seed's recorded episodes 0 and 4, and on one HITL episode per seed "
        "on the held-out river that no reward head was fitted on:",
        "",
        *_claim_lines([c for c in claims if c["group"] == "reward_estimator"]),
    ]
    return [*out, ""]
