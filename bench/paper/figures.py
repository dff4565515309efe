"""The report's PNG figures, drawn from the ``results.json`` dict alone (matplotlib Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes

# The object-oriented Figure API renders with Agg without touching pyplot's global state
# or backend, so the protocol runs headless on servers and in tests.
from matplotlib.figure import Figure

NOVICE_COLOUR = "0.55"
# One fixed colour per method, so every figure and run uses the same legend.
METHOD_COLOURS: dict[str, str] = {
    "SPAR-H": "tab:red",
    "SPAR-P": "tab:orange",
    "SPAR-R": "tab:olive",
    "SPAR-D": "tab:purple",
    "IWR": "tab:blue",
    "HG-DAgger": "tab:cyan",
    "COACH": "tab:brown",
    "SPAR-HA": "tab:green",
    "SPAR-Q": "darkgoldenrod",
}

# Figure key -> file name; per-overseer figures get the model's name as a suffix.
FIGURE_FILES: dict[str, str] = {
    "per_checkpoint": "per_checkpoint.png",
    "final": "final.png",
    "sample_efficiency": "sample_efficiency.png",
    "reward_ep0_agent": "reward_estimate_ep0_agent.png",
    "reward_ep4_executed": "reward_estimate_ep4_executed.png",
    "online_rate": "online_intervention_rate.png",
    "online_trajectory": "online_trajectories.png",
    "sweep": "sweep.png",
}
CEILING_COLOURS = {"overseer_alone": "k", "bc_frozen": "tab:pink", "bc_unfrozen": "tab:gray"}


def figure_key(key: str, model: str) -> str:
    """The per-overseer key of a figure, e.g. ``final/attentive``."""
    return f"{key}/{model}"


def figure_file(key: str, model: str) -> str:
    """The file of a per-overseer figure, e.g. ``final_attentive.png``."""
    stem, ext = FIGURE_FILES[key].rsplit(".", 1)
    return f"{stem}_{model}.{ext}"


def _save(fig: Figure, path: Path) -> None:
    # No timestamp in the PNG metadata, so reruns write the same bytes.
    fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})


def _axes(figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def _colour(name: str) -> str:
    return METHOD_COLOURS.get(name, "k")


def _ci_errors(means: Sequence[float], cis: Sequence[Sequence[float]]) -> np.ndarray:
    m = np.asarray(means, dtype=float)
    ci = np.asarray(cis, dtype=float).reshape(len(m), 2)
    return np.stack([m - ci[:, 0], ci[:, 1] - m])  # (2, n) for yerr


def make_per_checkpoint(results: Mapping[str, Any]) -> Figure:
    """Grouped bars: Cp_i on IC i per method beside the novice on IC i (mean, CI95 over seeds)."""
    per = results["per_checkpoint"]
    names = ["novice", *results["methods"]]
    n_ckpt = len(per["novice"]["mean"])
    width = 0.8 / len(names)
    fig, ax = _axes((10, 4))
    x = np.arange(n_ckpt)
    for k, name in enumerate(names):
        e = per[name]
        colour = NOVICE_COLOUR if name == "novice" else _colour(name)
        ax.bar(
            x + (k - (len(names) - 1) / 2) * width,
            e["mean"],
            width,
            yerr=_ci_errors(e["mean"], e["ci95"]),
            capsize=2,
            color=colour,
            label="novice (baseline)" if name == "novice" else name,
        )
    ax.set_xticks(x, [f"Cp{i}\n(IC {i})" for i in range(n_ckpt)])
    ax.set_ylabel("episodic reward")
    n = len(per["novice"]["reward"])
    ax.set_title(f"Cp_i evaluated on the IC of episode i (mean over {n} seed(s), CI95)")
    ax.legend(ncol=4, fontsize=8)
    return fig


def make_final(results: Mapping[str, Any]) -> Figure:
    """Bars of Cp4's mean episodic reward over the five ICs, error bars = std over ICs."""
    fin = results["final"]
    names = ["novice", *results["methods"]]
    fig, ax = _axes((8, 4))
    means = [fin[m]["mean"] for m in names]
    stds = [fin[m]["std"] for m in names]
    colours = [NOVICE_COLOUR if m == "novice" else _colour(m) for m in names]
    ax.bar(names, means, yerr=stds, capsize=4, color=colours)
    ax.set_ylabel("episodic reward")
    n = len(fin["novice"]["rewards"])
    ax.set_title(f"Final checkpoint Cp4 on all five ICs (mean over {n} seed(s); std over ICs)")
    ax.tick_params(axis="x", labelrotation=20)
    return fig


def make_sample_efficiency(results: Mapping[str, Any]) -> Figure:
    """Final reward against the interventions consumed, per method, with the ceilings."""
    se = results["sample_efficiency"]
    fig, ax = _axes((9, 4.5))
    for m, rows in se["methods"].items():
        x = [r["interventions_used"] for r in rows]
        y = [r["mean"] for r in rows]
        ax.plot(x, y, marker="o", color=_colour(m), label=m)
    # The novice at the table's episode count, like every point of the figure.
    novice = (se.get("novice") or results["final"]["novice"])["mean"]
    ax.axhline(novice, color=NOVICE_COLOUR, ls="--", label="novice")
    for name, stats in (results.get("ceilings") or {}).items():
        ax.axhline(stats["mean"], color=CEILING_COLOURS[name], ls=":", label=name)
    ax.set_xlabel("interventions consumed per seed (mean over seeds)")
    ax.set_ylabel("final episodic reward (Cp4, five ICs)")
    ax.set_title(
        "Sample efficiency: reward against the corrections it took "
        f"({se.get('episodes', '?')} episode(s) per IC)"
    )
    ax.legend(ncol=3, fontsize=7)
    return fig


def make_sweep(sweep: Mapping[str, Any]) -> Figure:
    """Final reward against the update budget, one line per method and learning rate."""
    fig, ax = _axes((9, 4.5))
    styles = ["-", "--", ":", "-."]
    lrs = sorted({g["lr"] for g in sweep["grid"]})
    for m, rows in sweep["table"].items():
        for k, lr in enumerate(lrs):
            pts = sorted((r["gradient_steps"], r["mean"]) for r in rows if r["lr"] == lr)
            ax.plot(
                [p[0] for p in pts],
                [p[1] for p in pts],
                marker="o",
                ls=styles[k % len(styles)],
                color=_colour(m),
                label=f"{m}, lr {lr:g}",
            )
    ax.axhline(sweep["novice"]["mean"], color=NOVICE_COLOUR, ls="--", label="novice")
    ax.set_xscale("log")
    ax.set_xlabel("gradient steps per retrain (E x steps per epoch)")
    ax.set_ylabel("final episodic reward (Cp4)")
    ax.set_title(f"Update-budget sweep on reserved seeds {sweep['seeds']}")
    ax.legend(ncol=4, fontsize=6)
    return fig


def make_reward_estimate(series: Mapping[str, Any], title: str) -> Figure:
    """R_phi of the novice and of SPAR-H's Cp4 along one recorded episode, overrides marked."""
    novice = np.asarray(series["novice"], dtype=float)
    tuned = np.asarray(series["spar_h_cp4"], dtype=float)
    marks = np.flatnonzero(np.asarray(series["intervened"], dtype=bool))
    t = np.arange(len(novice))
    fig, ax = _axes((10, 3.5))
    ax.plot(t, novice, color=NOVICE_COLOUR, label="novice R_phi")
    ax.plot(t, tuned, color=_colour("SPAR-H"), label="SPAR-H Cp4 R_phi")
    for i, step in enumerate(marks):
        label = "intervention" if i == 0 else None
        ax.axvline(float(step), color="tab:green", alpha=0.25, lw=2, label=label)
    ax.set_xlabel("step")
    ax.set_ylabel("estimated reward")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


# Online arm -> (legend label, colour). The product default (SPAR-Q since issue 19) flies
# twice: without queries (its method's colour) and with them (a colour of its own).
ONLINE_ARM_STYLE = {
    "spar_h": ("SPAR-H, retrained online", METHOD_COLOURS["SPAR-H"]),
    "default": ("product default, retrained online", METHOD_COLOURS["SPAR-Q"]),
    "default_queries": ("product default with queries, retrained online", "darkmagenta"),
    "novice": ("novice, no learning", NOVICE_COLOUR),
}


def make_online_rate(online: Mapping[str, Any], model: str, reference: float | None) -> Figure:
    """Moving-average intervention rate of each online arm, first seed, one overseer model."""
    rec = online["per_seed"][0]
    arms = rec["overseers"][model]
    fig, ax = _axes((10, 3.5))
    for arm, arm_rec in arms.items():
        label, colour = ONLINE_ARM_STYLE.get(arm, (arm, "k"))
        ma = arm_rec["moving_average"]
        ax.plot(np.arange(len(ma)), ma, color=colour, label=label)
        ends = np.cumsum([s["steps"] for s in arm_rec["sorties"]])[:-1]
        for end in ends:
            ax.axvline(end, color=colour, ls=":", lw=1)
    ax.set_xlabel("step (sorties back to back; dotted lines = sortie boundaries)")
    ax.set_ylabel(f"intervention rate (moving avg, {online['window']} steps)")
    ax.set_title(f"Online deployment scenario, seed {rec['seed']}, {model} overseer")
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=0.8, label=f"paper's field run: < {reference}")
    peak = max(max(a["moving_average"], default=0.0) for a in arms.values())
    ax.set_ylim(0, max(0.3, 1.15 * peak))
    ax.legend(fontsize=8)
    return fig


def make_online_trajectories(online: Mapping[str, Any], model: str) -> Figure:
    """The product default's sorties on the river map: agent steps green, overrides red."""
    rec = online["per_seed"][0]
    river = rec["river"]
    fig, ax = _axes((9, 7))
    for bank in ("left_bank", "right_bank"):
        xy = np.asarray(river[bank], dtype=float)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1)
    first = True
    arm = "default" if "default" in rec["overseers"][model] else "spar_h"
    for k, sortie in enumerate(rec["overseers"][model][arm]["sorties"]):
        xy = np.asarray(sortie["xy"], dtype=float)
        over = np.asarray(sortie["intervened"], dtype=bool)
        ax.plot(xy[:, 0], xy[:, 1], color="0.7", lw=0.5)
        labels = ("agent action", "override", "end") if first else (None, None, None)
        ax.scatter(xy[~over, 0], xy[~over, 1], s=4, color="tab:green", label=labels[0])
        ax.scatter(xy[over, 0], xy[over, 1], s=8, color="tab:red", label=labels[1])
        ax.scatter(xy[-1:, 0], xy[-1:, 1], s=40, color="tab:orange", label=labels[2], zorder=3)
        ax.annotate(f"S{k + 1}", xy[0], fontsize=8)
        first = False
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(
        f"{ONLINE_ARM_STYLE[arm][0]}: sorties, seed {rec['seed']} (river {rec['river_seed']}), "
        f"{model} overseer"
    )
    ax.legend(fontsize=8, loc="best")
    return fig


def write_figures(results: Mapping[str, Any], out_dir: Path) -> dict[str, str]:
    """Draw every figure that the results support; returns {figure key: file name}."""
    out_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, tuple[str, Figure]] = {}
    for model, group in results["by_overseer"].items():
        view = {"methods": results["methods"], **group}
        figs[figure_key("per_checkpoint", model)] = (
            figure_file("per_checkpoint", model),
            make_per_checkpoint(view),
        )
        figs[figure_key("final", model)] = (figure_file("final", model), make_final(view))
        figs[figure_key("sample_efficiency", model)] = (
            figure_file("sample_efficiency", model),
            make_sample_efficiency(view),
        )
        est = group.get("reward_estimates")
        if est:
            for key, series, title in (
                ("reward_ep0_agent", "episode0_agent", "HITL episode 0 (agent actions)"),
                ("reward_ep4_executed", "episode4_executed", "HITL episode 4 (executed actions)"),
            ):
                figs[figure_key(key, model)] = (
                    figure_file(key, model),
                    make_reward_estimate(est[series], f"R_phi along {title}, {model} overseer"),
                )
    onl = results.get("online")
    reference = (results["config"].get("paper_reference") or {}).get("field_second_half_rate_below")
    if onl:
        for model in onl["models"]:
            figs[figure_key("online_rate", model)] = (
                figure_file("online_rate", model),
                make_online_rate(onl, model, reference),
            )
            figs[figure_key("online_trajectory", model)] = (
                figure_file("online_trajectory", model),
                make_online_trajectories(onl, model),
            )
    written: dict[str, str] = {}
    for key, (name, fig) in figs.items():
        _save(fig, out_dir / name)
        written[key] = name
    if results.get("sweep"):
        written["sweep"] = FIGURE_FILES["sweep"]  # drawn by the sweep run (write_sweep_figure)
    return written


def write_sweep_figure(sweep: Mapping[str, Any], out_dir: Path) -> str:
    """Draw the sweep's figure beside its JSON; returns the file name."""
    _save(make_sweep(sweep), out_dir / FIGURE_FILES["sweep"])
    return FIGURE_FILES["sweep"]
