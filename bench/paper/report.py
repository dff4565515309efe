"""``report.md``: the tables, the figures and the claims verdicts, rendered from results.json."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.paper.figures import FIGURE_FILES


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


def _verdict(holds: bool | None) -> str:
    return {True: "**yes**", False: "**no**", None: "not tested"}[holds]


def _section_config(results: Mapping[str, Any]) -> list[str]:
    cfg = results["config"]
    rows = [[k, f"`{cfg[k]}`"] for k in sorted(cfg) if k != "notes"]
    return ["## Setup", "", *_table(["setting", "value"], rows), ""]


def _section_table1(results: Mapping[str, Any]) -> list[str]:
    t = results["table1"]
    first, paper = t["first_seed"], t["paper"]
    out = [
        "## 1. HITL demonstration data (the paper's table of HITL demonstration statistics)",
        "",
        f"Five HITL rollouts of the shipped novice with the scripted overseer, seed "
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
        "## 2. Evaluation 1: each checkpoint on the IC of the episode it was just trained on",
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
    if "per_checkpoint" in figures:
        out += ["", f"![per-checkpoint evaluation]({figures['per_checkpoint']})"]
    return [*out, ""]


def _section_final(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    fin = results["final"]
    order = results["ranking"]
    out = [
        "## 3. Evaluation 2: the final checkpoint Cp4 on all five ICs",
        "",
        "`mean`: mean over seeds of the mean episodic reward over the five ICs; `std`: the "
        "paper's error bar (standard deviation over the five ICs), averaged over seeds; "
        "`std across seeds`: spread of the per-seed means; `CI95`: percentile bootstrap "
        "of the mean over seeds (10,000 resamples, seeded). One seed gives a zero-width "
        "interval.",
        "",
    ]
    rows = []
    for name in [*order, "novice"]:
        e = fin[name]
        rank = str(order.index(name) + 1) if name in order else "baseline"
        rows.append(
            [
                rank,
                name,
                _f(e["mean"]),
                _f(e["std"]),
                _f(e["std_across_seeds"]),
                _ci(e["ci95"]),
                ", ".join(_f(m, 1) for m in e["per_seed_mean"]),
            ]
        )
    header = ["Rank", "Method", "mean", "std", "std across seeds", "CI95", "per-seed means"]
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
    if "final" in figures:
        out += ["", f"![final checkpoint evaluation]({figures['final']})"]
    return [*out, ""]


def _section_reward_estimates(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    est = results.get("reward_estimates")
    out = ["## 4. The reward estimator R_phi before and after SPAR-H", ""]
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
    }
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
        if key in figures:
            out += ["", f"![{key}]({figures[key]})"]
    return [*out, ""]


def _claim_lines(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    out = [f"- {c['claim']}: {_verdict(c['holds'])}. {c['evidence']}." for c in claims]
    tested = [c for c in claims if c["holds"] is not None]
    n_yes = sum(bool(c["holds"]) for c in tested)
    return [*out, "", f"{n_yes} of {len(tested)} tested claims hold in this run."]


def _section_claims(results: Mapping[str, Any]) -> list[str]:
    claims = results["claims"]
    t1 = results["table1"]
    ours = t1["across_seeds"]["intervention_rate"]["mean"]
    paper = t1["paper"]["overall"]["intervention_rate"]
    out = [
        "## 5. Do the paper's claims hold here?",
        "",
        "Each claim is judged mechanically from the numbers above; no method was tuned to "
        "reach a ranking. Context: our scripted overseer intervened on "
        f"{_pct(ours)} of the HITL steps (mean over seeds), the paper's human on "
        f"{_pct(paper)}, so every method here learns from fewer corrections.",
        "",
        "The claims about the final ranking and the per-checkpoint evaluation:",
        "",
        *_claim_lines([c for c in claims if c["group"] == "issue"]),
        "",
        "The paper's claims about the reward estimator (its two reward-estimate figures), "
        "judged on every seed's recorded episodes 0 and 4:",
        "",
        *_claim_lines([c for c in claims if c["group"] == "reward_estimator"]),
    ]
    return [*out, ""]


def _section_online(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    onl = results.get("online")
    out = ["## 6. Online deployment scenario (the paper's field protocol, in simulation)", ""]
    if not onl:
        return [*out, "Not run.", ""]
    rec = onl["per_seed"][0]
    cfg = rec["settings"]
    out += [
        f"{cfg['n_sorties']} consecutive battery-limited sorties ({cfg['sortie_steps']} steps "
        f"each at most) on stretches of one river (river seed {rec['river_seed']}); "
        f"SPAR-H retrains every {cfg['retrain_every']} steps on that window's steps when it "
        "holds at least one intervention, carrying weights forward across sorties; the "
        "baseline flies the novice without learning from the same starts with the same "
        f"overseer. Moving average over {onl['window']} steps. Seed {rec['seed']}:",
        "",
    ]
    rows = []
    for k, (a, b) in enumerate(
        zip(rec["spar_h"]["sorties"], rec["novice"]["sorties"], strict=True)
    ):
        rows.append(
            [
                str(k + 1),
                f"{a['steps']} / {a['interventions']} / {_pct(a['intervention_rate'])} / "
                f"{_f(a['reward'], 0)} / {a['end_reason']}",
                f"{b['steps']} / {b['interventions']} / {_pct(b['intervention_rate'])} / "
                f"{_f(b['reward'], 0)} / {b['end_reason']}",
                str(a["retrains"]),
            ]
        )
    out += _table(
        [
            "Sortie",
            "SPAR-H online (steps / interventions / rate / reward / end)",
            "Novice, no learning",
            "retrains",
        ],
        rows,
    )
    out += [
        "",
        f"Second half of the flight, mean moving-average intervention rate: SPAR-H "
        f"{_f(rec['spar_h']['second_half_moving_average_mean'], 3)}, novice "
        f"{_f(rec['novice']['second_half_moving_average_mean'], 3)} (the paper's field run: "
        "below 0.23).",
        "",
        f"Over all {len(onl['per_seed'])} seed(s):",
        "",
    ]
    rows = []
    for arm, label in (("spar_h", "SPAR-H online"), ("novice", "novice, no learning")):
        a = onl["across_seeds"][arm]
        rows.append(
            [
                label,
                f"{_pct(a['intervention_rate']['mean'])} ± {_pct(a['intervention_rate']['std'])}",
                f"{_f(a['second_half_moving_average_mean']['mean'], 3)} "
                f"{_ci(a['second_half_moving_average_mean']['ci95'])}",
                f"{_f(a['reward']['mean'], 1)} ± {_f(a['reward']['std'], 1)}",
            ]
        )
    out += _table(["Arm", "intervention rate", "2nd-half moving avg (CI95)", "total reward"], rows)
    for key in ("online_rate", "online_trajectory"):
        if key in figures:
            out += ["", f"![{key}]({figures[key]})"]
    return [*out, ""]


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
    t1 = results["table1"]
    first, paper = t1["first_seed"], t1["paper"]["overall"]
    across = t1["across_seeds"]
    n_seeds = len(t1["per_seed"])
    fin = results["final"]
    issue = [c for c in results["claims"] if c["group"] == "issue"]
    tested = [c for c in issue if c["holds"] is not None]
    return [
        "## Summary",
        "",
        f"- HITL data, seed {first['seed']}: {first['overall']['steps']} steps, "
        f"{first['overall']['interventions']} interventions, "
        f"{_pct(first['overall']['intervention_rate'])}; over {n_seeds} seed(s) "
        f"{_f(across['steps']['mean'], 1)} steps and "
        f"{_pct(across['intervention_rate']['mean'])} on average (paper: "
        f"{paper['steps']} steps, {paper['interventions']} interventions, "
        f"{_pct(paper['intervention_rate'])}).",
        "- Final checkpoint, mean episodic reward over seeds (best first): "
        + ", ".join(f"{m} {_f(fin[m]['mean'])}" for m in results["ranking"])
        + f"; the novice {_f(fin['novice']['mean'])}.",
        f"- The paper's claims: {sum(bool(c['holds']) for c in tested)} of {len(tested)} "
        "hold here ("
        + "; ".join(f"{c['claim']}: {_verdict(c['holds'])}" for c in issue)
        + "). Details in section 5.",
        "",
    ]


def render_report(results: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """The whole Markdown report; ``figures`` maps figure keys to PNG names beside it."""
    lines = [
        "# SPAR-H: the paper's simulated protocol, reproduced",
        "",
        "Generated by `spar bench paper` (bench/paper). Every number below is in "
        "`results.json` beside this file.",
        "",
    ]
    lines += _section_summary(results)
    lines += _section_config(results)
    lines += _section_table1(results)
    lines += _section_per_checkpoint(results, figures)
    lines += _section_final(results, figures)
    lines += _section_reward_estimates(results, figures)
    lines += _section_claims(results)
    lines += _section_online(results, figures)
    lines += _section_notes(results)
    return "\n".join(lines).rstrip() + "\n"


__all__ = ["FIGURE_FILES", "render_report"]
