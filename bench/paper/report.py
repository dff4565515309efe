"""``report.md``: the tables, the figures and the claims verdicts, rendered from results.json."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from bench.paper.figures import FIGURE_FILES, figure_key
from bench.paper.markdown import bold, ci, count_verdicts, figure, num, pct, table
from bench.paper.report_at_best import section_at_best
from bench.paper.report_protocol import (
    CEILING_LABELS,
    section_claims,
    section_config,
    section_final,
    section_heldout_and_ceilings,
    section_per_checkpoint,
    section_reward_estimates,
    section_sample_efficiency,
    section_table1,
)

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
                    f"{pct(a['intervention_rate']['mean'])} ± {pct(a['intervention_rate']['std'])}",
                    f"{pct(a['last_two_sorties_rate']['mean'])} "
                    f"{ci(a['last_two_sorties_rate']['ci95'])}",
                    f"{num(a['second_half_moving_average_mean']['mean'], 3)} "
                    f"{ci(a['second_half_moving_average_mean']['ci95'])}",
                    f"{num(a['reward']['mean'], 1)} ± {num(a['reward']['std'], 1)}",
                ]
            )
        out += table(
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
                f"{ARM_LABELS.get(arm, arm)}: last-two-sorties rate {pct(v['mean_rate'])} vs "
                f"{v['fraction']} x the novice's {pct(v['novice_mean_rate'])}; per-seed "
                f"difference to that target {num(d['mean'], 3)} {ci(d['ci95'])}: "
                f"{bold(v['verdict'])} (at most {v['fraction']} x the novice's).",
            ]
        if "field_second_half_rate_below" in ref:
            out += [
                "",
                f"Paper's field run: second-half moving average below "
                f"{ref['field_second_half_rate_below']} ({ref['field_second_half_rate_source']}).",
            ]
        out += figure(figures, figure_key("online_rate", model), f"online rate, {model}")
        out += figure(figures, figure_key("online_trajectory", model), f"online map, {model}")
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
            f"- {model} overseer: HITL data {num(across['steps']['mean'], 1)} steps and "
            f"{pct(across['intervention_rate']['mean'])} interventions per seed on average "
            f"(paper: {t1['paper']['overall']['steps']} steps, "
            f"{pct(t1['paper']['overall']['intervention_rate'])}); final mean reward (best "
            "first): "
            + ", ".join(f"{m} {num(fin[m]['mean'])}" for m in g["ranking"])
            + f"; the novice {num(fin['novice']['mean'])}. The paper's ranking claims: "
            + count_verdicts(issue, "claims")
            + ".",
        ]
    acc = results["acceptance"]
    if acc:
        out += [
            f"- Acceptance targets for the product default ({default}): "
            + "; ".join(f"{a['criterion']}: {bold(a['verdict'])}" for a in acc)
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
        f"- {a['criterion']}: {bold(a['verdict'])}. {a['evidence']}." for a in results["acceptance"]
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
                    f"{num(e['mean'])} {ci(e['ci95'])}",
                    f"{num(d['mean'])} {ci(d['ci95'])} {d['verdict']}" if d else "",
                    f"{num(h['mean'])} {ci(h['ci95'])}",
                    ", ".join(num(m, 1) for m in e["per_seed_mean"]),
                ]
            )
    header = ["Overseer", "Controller", "final (CI95)", "vs novice", "held-out", "per seed"]
    return [*out, *table(header, rows), ""]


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
        f"incoming policy. The novice on these seeds: {num(sw['novice']['mean'])}. Seeds "
        f"disjoint from every reported seed: {'yes' if sw['seeds_disjoint'] else 'NO'}.",
        "",
    ]
    labels = [g["label"] for g in sw["grid"]]
    rows = []
    for m, cells in sw["table"].items():
        row = [m]
        for c in cells:
            acc = num(c["policy_pref_acc"]) if c["policy_pref_acc"] is not None else "-"
            kl = num(c["kl"], 3) if c["kl"] is not None else "-"
            row.append(f"{num(c['mean'])} (acc {acc}, KL {kl})")
        rows.append(row)
    out += table(["Method", *labels], rows)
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
    out += figure(figures, "sweep", "update-budget sweep")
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
                f"- {m}: the shared (authors') budget gives {num(authors['mean'])}, its best "
                f"grid point ({best['label']}) {num(best['mean'])}, so it gains from {word} update "
                f"budget on the reserved seeds (novice {num(sw['novice']['mean'])})."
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
                f"{num(target)}; behaviour cloning of the overseer on every step reaches "
                f"{num(ceil['bc_frozen']['mean'])} (GRU frozen) and "
                f"{num(ceil['bc_unfrozen']['mean'])} (unfrozen), the overseer alone "
                f"{num(ceil['overseer_alone']['mean'])}; ceilings at or above the target: "
                f"{', '.join(CEILING_LABELS[c] for c in reach) or 'none'}. {default} reaches "
                f"{num(fin[default]['mean'])}."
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
                f"overseer would have chosen on {num(100 * agree['mean'])} % of them (mean "
                f"over {agree['n']} seeds, t CI95 [{num(100 * agree['ci95'][0])}, "
                f"{num(100 * agree['ci95'][1])}] %; both compared as the motion flown under "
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
                f"{num(at_cap['mean'])} {ci(at_cap['ci95'])}: {cap} of this overseer's "
                f"labels {enough} to reach the target {num(target)} by imitation alone; "
                f"{default}'s {cap} interventions (or fewer) reach "
                f"{num(_at_budget(g, default, cap))}."
            )
        if default in g["final"] and "SPAR-H" in g["final"]:
            d = g["versus_novice"][default]
            h = g["versus_novice"]["SPAR-H"]
            out.append(
                f"- {model} overseer: {default} minus the novice {num(d['mean'])} {ci(d['ci95'])} "
                f"({d['verdict']}); SPAR-H minus the novice {num(h['mean'])} {ci(h['ci95'])} "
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
    lines += section_config(results)
    for model in results["by_overseer"]:
        view = _group_view(results, model)
        lines += [f"## The protocol with the {model} overseer", ""]
        lines += section_table1(view)
        lines += section_per_checkpoint(view, figures)
        lines += section_final(view, figures)
        lines += section_heldout_and_ceilings(view)
        lines += section_sample_efficiency(view, figures)
        lines += section_at_best(view)
        lines += section_reward_estimates(view, figures)
        lines += section_claims(view)
    lines += _section_further(results)
    lines += _section_sweep(results, figures)
    lines += _section_online(results, figures)
    lines += _section_what_worked(results)
    lines += _section_notes(results)
    return "\n".join(lines).rstrip() + "\n"


__all__ = ["FIGURE_FILES", "render_report"]
