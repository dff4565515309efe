"""``report.md``: the tables, the figures and the claims verdicts, rendered from results.json."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.paper.figures import FIGURE_FILES, figure_key
from bench.paper.report_at_best import section_at_best

CEILING_LABELS = {
    "overseer_alone": "overseer alone",
    "bc_frozen": "BC of the overseer, GRU frozen",
    "bc_unfrozen": "BC of the overseer, GRU unfrozen",
}


def _f(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return f"{100 * x:.2f} %"


def _ci(ci: Sequence[float]) -> str:
    return f"[{_f(ci[0])}, {_f(ci[1])}]"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _verdict(verdict: str) -> str:
    return f"**{verdict}**"


def _fig(figures: Mapping[str, str], key: str, alt: str) -> list[str]:
    return ["", f"![{alt}]({figures[key]})"] if key in figures else []


def _section_config(results: Mapping[str, Any]) -> list[str]:
    cfg = results["config"]
    rows = [[k, f"`{cfg[k]}`"] for k in sorted(cfg) if k != "notes"]
    return ["## Setup", "", *_table(["setting", "value"], rows), ""]


def _section_table1(results: Mapping[str, Any]) -> list[str]:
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
                _pct(ep["intervention_rate"]),
                ep["end_reason"],
                "yes" if ep["terminal_excluded"] else "no",
                f"{ref['steps']} / {ref['interventions']} / {_pct(ref['intervention_rate'])}",
            ]
        )
    o, po = first["overall"], paper["overall"]
    rows.append(
        [
            "**Overall**",
            f"**{o['steps']}**",
            f"**{o['interventions']}**",
            f"**{_pct(o['intervention_rate'])}**",
            "",
            "",
            f"**{po['steps']} / {po['interventions']} / {_pct(po['intervention_rate'])}**",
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
    out += _table(header, rows)
    out += ["", "All seeds (each seed: five episodes on its own river):", ""]
    rows = [
        [str(p["seed"]), str(p["steps"]), str(p["interventions"]), _pct(p["intervention_rate"])]
        for p in t["per_seed"]
    ]
    a = t["across_seeds"]
    rows.append(
        [
            "**mean ± std (CI95)**",
            f"{_f(a['steps']['mean'], 1)} ± {_f(a['steps']['std'], 1)} {_ci(a['steps']['ci95'])}",
            f"{_f(a['interventions']['mean'], 1)} ± {_f(a['interventions']['std'], 1)} "
            f"{_ci(a['interventions']['ci95'])}",
            f"{_pct(a['intervention_rate']['mean'])} ± {_pct(a['intervention_rate']['std'])}",
        ]
    )
    out += _table(["Seed", "Steps", "Interventions", "Intervention rate"], rows)
    return [*out, ""]


def _section_per_checkpoint(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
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
        cells = [f"{_f(e['mean'][i])} ± {_f(e['std'][i])}" for i in range(n_ckpt)]
        if name == "novice":
            cells += ["", ""]
        else:
            g = e["gain_over_novice"]
            cells += [
                f"{_f(g['mean'])} {_ci(g['ci95'])}",
                f"{e['checkpoints_above_novice']}/{n_ckpt}",
            ]
        rows.append([name, *cells])
    header = ["Method", *[f"Cp{i}" for i in range(n_ckpt)], "Gain vs novice", "Cp > novice"]
    out += _table(header, rows)
    out += _fig(figures, figure_key("per_checkpoint", results["model"]), "per-checkpoint")
    return [*out, ""]


def _section_final(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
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
                _f(e["mean"]),
                _f(e["std"]),
                _f(e["std_across_seeds"]),
                _ci(e["ci95"]),
                f"{_f(d['mean'])} {_ci(d['ci95'])} {d['verdict']}" if d else "",
                ", ".join(_f(m, 1) for m in e["per_seed_mean"]),
            ]
        )
    header = ["Rank", "Method", "mean", "std", "std across seeds", "CI95", "vs novice", "per seed"]
    out += _table(header, rows)
    diverged = [
        f"{m} ({fin[m]['diverged_retrains']})" for m in order if fin[m]["diverged_retrains"]
    ]
    if diverged:
        out += [
            "",
            "Retrains whose loss became non-finite (the incoming weights were kept, as the "
            "product's validation gate would): " + ", ".join(diverged) + ".",
        ]
    out += _fig(figures, figure_key("final", results["model"]), "final checkpoint")
    return [*out, ""]


def _section_heldout_and_ceilings(results: Mapping[str, Any]) -> list[str]:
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
                f"{_f(train['mean'])} {_ci(train['ci95'])}",
                f"{_f(h['mean'])} {_ci(h['ci95'])}" if h else "",
                f"{_f(d['mean'])} {_ci(d['ci95'])} {d['verdict']}" if d else "",
                " / ".join(_pct(c) if c is not None else "n/a" for c in closed) if closed else "",
            ]
        )
    header = [
        "Controller",
        "training ICs (CI95)",
        "held-out ICs (CI95)",
        "held-out vs novice (paired)",
        "gap closed to BC frozen / overseer alone",
    ]
    return [*out, *_table(header, rows), ""]


def _section_sample_efficiency(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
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
        rows.append([m, *[f"{_f(c['mean'])} ({_f(c['interventions_used'], 0)})" for c in cells]])
    if se.get("bc_labels"):
        rows.append(
            [
                "BC of the overseer on n random steps, GRU frozen (labels)",
                *[f"{_f(c['mean'])} ({_f(c['labels'], 0)})" for c in se["bc_labels"]],
            ]
        )
    out += _table(["Method", *[f"n = {b}" for b in se["budgets"]]], rows)
    ceil = results.get("ceilings") or {}
    out += [
        "",
        f"Floor: the novice {_f((se.get('novice') or results['final']['novice'])['mean'])}; "
        "ceilings: "
        + ", ".join(f"{CEILING_LABELS[c]} {_f(v['mean'])}" for c, v in ceil.items())
        + ".",
    ]
    out += _fig(figures, figure_key("sample_efficiency", results["model"]), "sample efficiency")
    return [*out, ""]


def _section_reward_estimates(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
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
                    _f(m["intervened"], 3),
                    _f(m["approved"], 3),
                    _f(m["difference"], 3),
                ]
            )
    out += _table(["Series", "Net", "mean R (intervened)", "mean R (approved)", "difference"], rows)
    out += ["", "Change of the margin (Cp4 minus novice) over all seeds:", ""]
    rows = []
    for key, label in labels.items():
        a = est["across_seeds"][key]
        ch = a["change"]
        rows.append(
            [
                label,
                f"{_f(ch['mean'], 3)} {_ci(ch['ci95'])}" if ch else "n/a",
                str(a["seeds_with_margins"]),
            ]
        )
    out += _table(["Series", "mean change (CI95)", "seeds"], rows)
    for key in ("reward_ep0_agent", "reward_ep4_executed"):
        out += _fig(figures, figure_key(key, results["model"]), key)
    return [*out, ""]


def _count_verdicts(claims: Sequence[Mapping[str, Any]]) -> str:
    tested = [c for c in claims if c["verdict"] != "not tested"]
    counts = {v: sum(c["verdict"] == v for c in tested) for v in _VERDICTS}
    return (
        f"of {len(tested)} tested claims, {counts['holds']} hold, {counts['does not hold']} "
        f"do not hold, {counts['inconclusive']} are inconclusive"
    )


_VERDICTS = ("holds", "does not hold", "inconclusive")


def _claim_lines(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    out = [f"- {c['claim']}: {_verdict(c['verdict'])}. {c['evidence']}." for c in claims]
    return [*out, "", f"In this run, {_count_verdicts(claims)}."]


def _fewer_or_more(ours: float, paper: float) -> str:
    if ours < paper:
        return "fewer"
    return "more" if ours > paper else "as many"


def _section_claims(results: Mapping[str, Any]) -> list[str]:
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
        f"{results['model']} overseer intervened on {_pct(ours)} of the HITL steps (mean "
        f"over seeds), the paper's human on {_pct(paper)}, so the methods here learn from "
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


ARM_LABELS = {"spar_h": "SPAR-H online", "default": "product default online", "novice": "novice"}


def _section_online(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    onl = results.get("online")
    out = ["## Online deployment scenario (the paper's field protocol, in simulation)", ""]
    if not onl:
        return [*out, "Not run.", ""]
    rec = onl["per_seed"][0]
    cfg = rec["settings"]
    ref = results["config"].get("paper_reference") or {}
    out += [
        f"{cfg['n_sorties']} consecutive battery-limited sorties ({cfg['sortie_steps']} steps "
        "each at most) on stretches of one river per seed; a learning arm retrains every "
        f"{cfg['retrain_every']} steps on that window's steps when it holds at least one "
        "intervention, carrying weights forward across sorties: SPAR-H with the bench's "
        "retrain config (setup table), the product default with its own; the novice flies "
        "without learning from the same starts with the same overseer. Moving average over "
        f"{onl['window']} steps.",
        "",
    ]
    for model in onl["models"]:
        g = onl["by_overseer"][model]
        out += [f"### {model} overseer, over {len(onl['per_seed'])} seed(s)", ""]
        rows = []
        for arm in g["arms"]:
            a = g["across_seeds"][arm]
            rows.append(
                [
                    ARM_LABELS.get(arm, arm),
                    f"{_pct(a['intervention_rate']['mean'])} ± "
                    f"{_pct(a['intervention_rate']['std'])}",
                    f"{_pct(a['last_two_sorties_rate']['mean'])} "
                    f"{_ci(a['last_two_sorties_rate']['ci95'])}",
                    f"{_f(a['second_half_moving_average_mean']['mean'], 3)} "
                    f"{_ci(a['second_half_moving_average_mean']['ci95'])}",
                    f"{_f(a['reward']['mean'], 1)} ± {_f(a['reward']['std'], 1)}",
                ]
            )
        out += _table(
            [
                "Arm",
                "intervention rate",
                "last two sorties (CI95)",
                "2nd-half moving avg (CI95)",
                "total reward",
            ],
            rows,
        )
        for arm, v in g["versus_novice"].items():
            d = v["difference_to_target"]
            out += [
                "",
                f"{ARM_LABELS.get(arm, arm)}: last-two-sorties rate {_pct(v['mean_rate'])} vs "
                f"{v['fraction']} x the novice's {_pct(v['novice_mean_rate'])}; per-seed "
                f"difference to that target {_f(d['mean'], 3)} {_ci(d['ci95'])}: "
                f"{_verdict(v['verdict'])} (at most {v['fraction']} x the novice's).",
            ]
        if "field_second_half_rate_below" in ref:
            out += [
                "",
                f"Paper's field run: second-half moving average below "
                f"{ref['field_second_half_rate_below']} ({ref['field_second_half_rate_source']}).",
            ]
        out += _fig(figures, figure_key("online_rate", model), f"online rate, {model}")
        out += _fig(figures, figure_key("online_trajectory", model), f"online map, {model}")
        out += [""]
    return out


OVERSEER_NOTE = (
    "The overseer is scripted and near-perfect by default (it intervenes whenever its "
    "lookahead or inefficiency test says so); `--overseer-mistake-rate` (with "
    "`--overseer-mistake-kind`) models an imperfect human."
)


def _overseer_note(results: Mapping[str, Any]) -> str:
    settings = results["config"].get("settings") or {}
    if "overseer_mistake_rate" not in settings:
        return OVERSEER_NOTE
    return (
        f"{OVERSEER_NOTE} This run: mistake rate `{settings['overseer_mistake_rate']}`, "
        f"kind `{settings.get('overseer_mistake_kind')}`."
    )


def _section_notes(results: Mapping[str, Any]) -> list[str]:
    # The overseer note is the report's own (not in results.json's notes), so it
    # follows the settings the run recorded.
    notes = [*results["config"].get("notes", []), _overseer_note(results)]
    return ["## Notes on choices the paper leaves open", "", *[f"- {n}" for n in notes], ""]


def _section_summary(results: Mapping[str, Any]) -> list[str]:
    out = ["## Summary", ""]
    ran = list(results["by_overseer"])
    known = ("conservative", "attentive")
    skipped = [m for m in known if m not in ran]
    out.append(
        f"- Overseer models in this run: {', '.join(ran)}"
        + (f"; not run here: {', '.join(skipped)} (`--overseer-models`)." if skipped else ".")
    )
    default = results["config"]["product_default"]["method"]
    for model, g in results["by_overseer"].items():
        t1 = g["table1"]
        across = t1["across_seeds"]
        fin = g["final"]
        issue = [c for c in g["claims"] if c["group"] == "issue"]
        out += [
            f"- {model} overseer: HITL data {_f(across['steps']['mean'], 1)} steps and "
            f"{_pct(across['intervention_rate']['mean'])} interventions per seed on average "
            f"(paper: {t1['paper']['overall']['steps']} steps, "
            f"{_pct(t1['paper']['overall']['intervention_rate'])}); final mean reward (best "
            "first): "
            + ", ".join(f"{m} {_f(fin[m]['mean'])}" for m in g["ranking"])
            + f"; the novice {_f(fin['novice']['mean'])}. The paper's ranking claims: "
            + _count_verdicts(issue)
            + ".",
        ]
    acc = results["acceptance"]
    if acc:
        out += [
            f"- Acceptance targets for the product default ({default}): "
            + "; ".join(f"{a['criterion']}: {_verdict(a['verdict'])}" for a in acc)
            + ".",
        ]
    return [*out, ""]


def _section_acceptance(results: Mapping[str, Any]) -> list[str]:
    out = [
        "## Acceptance targets of the product default",
        "",
        f"Reported seeds {results['config']['seeds']}, further seeds "
        f"{results['config']['further_seeds']} (no choice used either: the sweep ran on the "
        f"reserved seeds {results['config']['reserved_seeds'][0]}.."
        f"{results['config']['reserved_seeds'][1]}). Each verdict is computed from the numbers.",
        "",
    ]
    out += [
        f"- {a['criterion']}: {_verdict(a['verdict'])}. {a['evidence']}."
        for a in results["acceptance"]
    ]
    return [*out, ""]


def _section_further(results: Mapping[str, Any]) -> list[str]:
    further = results.get("further") or {}
    if not further:
        return []
    out = [
        "## Further seeds (no choice used them)",
        "",
        "Only the novice and the product default run on these seeds (HITL data, Cp0..Cp4, "
        "evaluations on the training and the held-out ICs).",
        "",
    ]
    rows = []
    for model, g in further.items():
        for name, e in g["final"].items():
            d = g["versus_novice"].get(name)
            h = g["heldout"][name]
            rows.append(
                [
                    model,
                    name,
                    f"{_f(e['mean'])} {_ci(e['ci95'])}",
                    f"{_f(d['mean'])} {_ci(d['ci95'])} {d['verdict']}" if d else "",
                    f"{_f(h['mean'])} {_ci(h['ci95'])}",
                    ", ".join(_f(m, 1) for m in e["per_seed_mean"]),
                ]
            )
    header = ["Overseer", "Controller", "final (CI95)", "vs novice", "held-out", "per seed"]
    return [*out, *_table(header, rows), ""]


def _section_sweep(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    sw = results.get("sweep")
    out = ["## Diagnosis: the update-budget sweep (reserved seeds)", ""]
    if not sw:
        return [*out, "No sweep.json beside this report (`spar bench paper --sweep`).", ""]
    out += [
        f"Every method through the protocol with each update budget, on the reserved seeds "
        f"{sw['seeds']} with the conservative overseer, {sw['eval_episodes']} sampled "
        "episodes per IC; Cp4's final reward (mean over seeds), and the last retrain's "
        "policy preference accuracy P(log pi(a^h) > log pi(a^a)) on D_pref and KL to the "
        f"incoming policy. The novice on these seeds: {_f(sw['novice']['mean'])}. Seeds "
        f"disjoint from every reported seed: {'yes' if sw['seeds_disjoint'] else 'NO'}.",
        "",
    ]
    labels = [g["label"] for g in sw["grid"]]
    rows = []
    for m, cells in sw["table"].items():
        row = [m]
        for c in cells:
            acc = _f(c["policy_pref_acc"]) if c["policy_pref_acc"] is not None else "-"
            kl = _f(c["kl"], 3) if c["kl"] is not None else "-"
            row.append(f"{_f(c['mean'])} (acc {acc}, KL {kl})")
        rows.append(row)
    out += _table(["Method", *labels], rows)
    choice = sw.get("choice")
    default = results["config"]["product_default"]["method"]
    if not choice:
        out += [
            "",
            f"This sweep did not cover the product default ({default}): its budget "
            "is chosen elsewhere (`core/learn/product_default.py`).",
        ]
    elif choice["method"] != default:
        out += [
            "",
            f"The sweep's choice is for {choice['method']}, which is not the shipped "
            f"product default ({default}).",
        ]
    else:
        out += [
            "",
            f"The product default's choice (its best grid point): {choice['method']} with "
            f"{10 * choice['steps_per_epoch']} gradient steps per retrain at lr {choice['lr']:g}; "
            "the shipped `core/learn/product_default.py` "
            + ("is this choice." if sw["product_default_is_choice"] else "is NOT this choice."),
        ]
    largest = max(g["steps_per_epoch"] for g in sw["grid"])
    at_edge = [m for m, b in sw["best"].items() if b["steps_per_epoch"] == largest]
    out += [
        "",
        f"Methods whose best point is at the grid's largest budget ({10 * largest} steps), "
        f"for which a larger one might do better still: {', '.join(at_edge) or 'none'}.",
    ]
    out += _fig(figures, "sweep", "update-budget sweep")
    return [*out, ""]


def _section_what_worked(results: Mapping[str, Any]) -> list[str]:
    default = results["config"]["product_default"]["method"]
    out = ["## What made learning work here, and what did not", ""]
    sw = results.get("sweep")
    if sw:
        for m, cells in sw["table"].items():
            authors = next(
                (c for c in cells if c["steps_per_epoch"] == 1 and c["lr"] == 3e-4), None
            )
            best = sw["best"][m]
            if authors is None:
                continue
            word = "more" if best["gradient_steps"] > authors["gradient_steps"] else "no more"
            out.append(
                f"- {m}: the shared (authors') budget gives {_f(authors['mean'])}, its best "
                f"grid point ({best['label']}) {_f(best['mean'])}, so it gains from {word} update "
                f"budget on the reserved seeds (novice {_f(sw['novice']['mean'])})."
            )
    for model, g in results["by_overseer"].items():
        vs = g["versus_novice"]
        better = [m for m, d in vs.items() if d["verdict"] == "holds"]
        worse = [m for m, d in vs.items() if d["verdict"] == "does not hold"]
        unclear = [m for m, d in vs.items() if d["verdict"] == "inconclusive"]
        out.append(
            f"- {model} overseer, paired against the novice: clearly better "
            f"{', '.join(better) or 'none'}; clearly worse {', '.join(worse) or 'none'}; "
            f"inconclusive {', '.join(unclear) or 'none'}."
        )
        ceil = g.get("ceilings")
        # Beside the ceilings, everything at the ceilings' episode count (one per table).
        fin = g.get("ceilings_baseline") or g["final"]
        if ceil and default in fin:
            target = results["targets"]["ratio"] * fin["novice"]["mean"]
            reach = [c for c, v in ceil.items() if v["mean"] >= target]
            out.append(
                f"- {model} overseer: the target {results['targets']['ratio']}x the novice is "
                f"{_f(target)}; behaviour cloning of the overseer on every step reaches "
                f"{_f(ceil['bc_frozen']['mean'])} (GRU frozen) and "
                f"{_f(ceil['bc_unfrozen']['mean'])} (unfrozen), the overseer alone "
                f"{_f(ceil['overseer_alone']['mean'])}; ceilings at or above the target: "
                f"{', '.join(CEILING_LABELS[c] for c in reach) or 'none'}. {default} reaches "
                f"{_f(fin[default]['mean'])}."
            )
        agree = g.get("approved_label_agreement")
        if agree:
            lesson = {
                "holds": "approvals mostly carry the overseer's own choice",
                "does not hold": "approvals mostly teach the novice's own behaviour, and only "
                "interventions carry the overseer's",
                "inconclusive": "whether approvals mostly carry the overseer's choice is not "
                "settled by these seeds",
            }[agree["verdict"]]
            out.append(
                f"- {model} overseer: at the approved steps, the motion flown (the novice's "
                f"sample, which an anchor on approvals keeps likely) is the motion the "
                f"overseer would have chosen on {_f(100 * agree['mean'])} % of them (mean "
                f"over {agree['n']} seeds, t CI95 [{_f(100 * agree['ci95'][0])}, "
                f"{_f(100 * agree['ci95'][1])}] %; both compared as the motion flown under "
                f"the env's action switches): {lesson}."
            )
        bc_n = (g.get("sample_efficiency") or {}).get("bc_labels")
        cap = str(results["targets"]["interventions"])
        at_cap = next((c for c in bc_n or [] if c["budget"] == cap), None)
        se_novice = (g.get("sample_efficiency") or {}).get("novice")
        if ceil and default in fin and at_cap is not None and se_novice:
            target = results["targets"]["ratio"] * se_novice["mean"]
            enough = "are enough" if at_cap["mean"] >= target else "are not enough"
            out.append(
                f"- {model} overseer: with {cap} labels (the target's intervention cap) on "
                f"random steps, behaviour cloning of the overseer reaches "
                f"{_f(at_cap['mean'])} {_ci(at_cap['ci95'])}: {cap} of this overseer's "
                f"labels {enough} to reach the target {_f(target)} by imitation alone; "
                f"{default}'s {cap} interventions (or fewer) reach "
                f"{_f(_at_budget(g, default, cap))}."
            )
        if default in g["final"] and "SPAR-H" in g["final"]:
            d = g["versus_novice"][default]
            h = g["versus_novice"]["SPAR-H"]
            out.append(
                f"- {model} overseer: {default} minus the novice {_f(d['mean'])} {_ci(d['ci95'])} "
                f"({d['verdict']}); SPAR-H minus the novice {_f(h['mean'])} {_ci(h['ci95'])} "
                f"({h['verdict']})."
            )
    return [*out, ""]


def _at_budget(group: Mapping[str, Any], method: str, budget: str) -> float:
    """``method``'s mean in the sample-efficiency table's column ``budget``."""
    rows = group["sample_efficiency"]["methods"][method]
    return float(next(r["mean"] for r in rows if r["budget"] == budget))


def _group_view(results: Mapping[str, Any], model: str) -> dict[str, Any]:
    return {**results["by_overseer"][model], "model": model, "config": results["config"]}


def render_report(results: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """The whole Markdown report; ``figures`` maps figure keys to PNG names beside it."""
    lines = [
        "# SPAR-H: the paper's simulated protocol, reproduced, beside the product default",
        "",
        "Generated by `spar bench paper` (bench/paper) from `results.json` beside this file; "
        "the paper's reference numbers used here are in its `config.paper_reference` and "
        "`table1.paper`, with their source.",
        "",
    ]
    lines += _section_summary(results)
    lines += _section_acceptance(results)
    lines += _section_config(results)
    for model in results["by_overseer"]:
        view = _group_view(results, model)
        lines += [f"## The protocol with the {model} overseer", ""]
        lines += _section_table1(view)
        lines += _section_per_checkpoint(view, figures)
        lines += _section_final(view, figures)
        lines += _section_heldout_and_ceilings(view)
        lines += _section_sample_efficiency(view, figures)
        lines += section_at_best(view)
        lines += _section_reward_estimates(view, figures)
        lines += _section_claims(view)
    lines += _section_further(results)
    lines += _section_sweep(results, figures)
    lines += _section_online(results, figures)
    lines += _section_what_worked(results)
    lines += _section_notes(results)
    return "\n".join(lines).rstrip() + "\n"


__all__ = ["FIGURE_FILES", "render_report"]
