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
}

FIGURE_FILES: dict[str, str] = {
    "per_checkpoint": "per_checkpoint.png",
    "final": "final.png",
    "reward_ep0_agent": "reward_estimate_ep0_agent.png",
    "reward_ep4_executed": "reward_estimate_ep4_executed.png",
    "online_rate": "online_intervention_rate.png",
    "online_trajectory": "online_trajectories.png",
}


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


def plot_per_checkpoint(results: Mapping[str, Any], path: Path) -> None:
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
    _save(fig, path)


def plot_final(results: Mapping[str, Any], path: Path) -> None:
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
    _save(fig, path)


def plot_reward_estimate(series: Mapping[str, Any], title: str, path: Path) -> None:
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
    _save(fig, path)


def plot_online_rate(online: Mapping[str, Any], path: Path) -> None:
    """Moving-average intervention rate of SPAR-H online vs the novice without learning."""
    rec = online["per_seed"][0]
    fig, ax = _axes((10, 3.5))
    for arm, label, colour in (
        ("spar_h", "SPAR-H, retrained online", _colour("SPAR-H")),
        ("novice", "novice, no learning", NOVICE_COLOUR),
    ):
        ma = rec[arm]["moving_average"]
        ax.plot(np.arange(len(ma)), ma, color=colour, label=label)
        ends = np.cumsum([s["steps"] for s in rec[arm]["sorties"]])[:-1]
        for end in ends:
            ax.axvline(end, color=colour, ls=":", lw=1)
    ax.set_xlabel("step (sorties back to back; dotted lines = sortie boundaries)")
    ax.set_ylabel(f"intervention rate (moving avg, {online['window']} steps)")
    ax.set_title(f"Online deployment scenario, seed {rec['seed']}")
    ax.axhline(0.23, color="k", ls="--", lw=0.8, label="paper's field run, 2nd half: < 0.23")
    peak = max(max(rec[arm]["moving_average"], default=0.0) for arm in ("spar_h", "novice"))
    ax.set_ylim(0, max(0.3, 1.15 * peak))
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_online_trajectories(online: Mapping[str, Any], path: Path) -> None:
    """The SPAR-H sorties on the river map: agent steps green, overrides red, ends orange."""
    rec = online["per_seed"][0]
    river = rec["river"]
    fig, ax = _axes((9, 7))
    for bank in ("left_bank", "right_bank"):
        xy = np.asarray(river[bank], dtype=float)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1)
    first = True
    for k, sortie in enumerate(rec["spar_h"]["sorties"]):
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
    ax.set_title(f"SPAR-H online sorties, seed {rec['seed']} (river {rec['river_seed']})")
    ax.legend(fontsize=8, loc="best")
    _save(fig, path)


def write_figures(results: Mapping[str, Any], out_dir: Path) -> dict[str, str]:
    """Draw every figure that the results support; returns {figure key: file name}."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, str] = {}
    plot_per_checkpoint(results, out_dir / FIGURE_FILES["per_checkpoint"])
    written["per_checkpoint"] = FIGURE_FILES["per_checkpoint"]
    plot_final(results, out_dir / FIGURE_FILES["final"])
    written["final"] = FIGURE_FILES["final"]
    est = results.get("reward_estimates")
    if est:
        plot_reward_estimate(
            est["episode0_agent"],
            "R_phi(s_t, a^a_t) along HITL episode 0 (agent actions)",
            out_dir / FIGURE_FILES["reward_ep0_agent"],
        )
        plot_reward_estimate(
            est["episode4_executed"],
            "R_phi(s_t, a^e_t) along HITL episode 4 (executed actions)",
            out_dir / FIGURE_FILES["reward_ep4_executed"],
        )
        written["reward_ep0_agent"] = FIGURE_FILES["reward_ep0_agent"]
        written["reward_ep4_executed"] = FIGURE_FILES["reward_ep4_executed"]
    onl = results.get("online")
    if onl:
        plot_online_rate(onl, out_dir / FIGURE_FILES["online_rate"])
        plot_online_trajectories(onl, out_dir / FIGURE_FILES["online_trajectory"])
        written["online_rate"] = FIGURE_FILES["online_rate"]
        written["online_trajectory"] = FIGURE_FILES["online_trajectory"]
    return written
