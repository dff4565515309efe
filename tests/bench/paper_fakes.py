"""Synthetic raw seed records in the protocol's format, for analysis/report/figure tests."""

from __future__ import annotations

from typing import Any

import numpy as np

ALL_METHODS = ["SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR", "HG-DAgger", "COACH", "SPAR-HA"]
BUDGETS = [25, 150]


def _episode_table(rng: np.random.Generator) -> list[dict[str, Any]]:
    rows = []
    for i in range(5):
        steps = int(rng.integers(20, 200))
        k = int(rng.integers(0, steps // 2))
        rows.append(
            {
                "episode": i,
                "steps": steps,
                "interventions": k,
                "intervention_rate": k / steps,
                "reward": float(rng.integers(0, 50)),
                "end_reason": "Idle",
                "terminal_excluded": bool(i % 2),
            }
        )
    return rows


def _online(seed: int, rng: np.random.Generator) -> dict[str, Any]:
    def arm(p: float) -> dict[str, Any]:
        sorties = []
        for k in range(2):
            n = int(rng.integers(15, 30))
            flags = [bool(v) for v in rng.random(n) < p]
            sorties.append(
                {
                    "sortie": k,
                    "steps": n,
                    "interventions": sum(flags),
                    "intervention_rate": sum(flags) / n,
                    "reward": float(n // 2),
                    "end_reason": "MaxStepReached",
                    "retrains": 1,
                    "intervened": flags,
                    "xy": np.cumsum(rng.normal(size=(n, 2)), axis=0).tolist(),
                }
            )
        steps = sum(s["steps"] for s in sorties)
        inter = sum(s["interventions"] for s in sorties)
        return {
            "last_two_sorties_rate": inter / steps,
            "sorties": sorties,
            "steps": steps,
            "interventions": inter,
            "intervention_rate": inter / steps,
            "reward": sum(s["reward"] for s in sorties),
            "retrains": 2,
        }

    t = np.linspace(0, 50, 30)
    return {
        "seed": seed,
        "river_seed": 600 + seed,
        "settings": {"n_sorties": 2, "sortie_steps": 30, "retrain_every": 10, "window": 10},
        "starts": [],
        "river": {
            "left_bank": np.stack([t, np.full_like(t, 5.0)], 1).tolist(),
            "right_bank": np.stack([t, np.full_like(t, -5.0)], 1).tolist(),
        },
        "overseers": {
            "conservative": {"spar_h": arm(0.1), "default": arm(0.05), "novice": arm(0.4)}
        },
    }


def _episodes(means: list[float]) -> list[list[float]]:
    """Two sampled episodes per IC averaging to ``means`` (the first one above the mean)."""
    return [[v + 0.5, v - 0.5] for v in means]


def fake_record(
    seed: int,
    methods: list[str],
    final_means: dict[str, float] | None = None,
    spread: dict[str, float] | None = None,
) -> dict[str, Any]:
    """One seed's raw record; ``final_means``/``spread`` control each method's Cp4 rewards."""
    rng = np.random.default_rng(seed)
    table = _episode_table(rng)
    steps = sum(r["steps"] for r in table)
    inter = sum(r["interventions"] for r in table)
    novice = [float(v) for v in rng.integers(5, 15, size=5)]
    per_method = {}
    for m in methods:
        mu = (final_means or {}).get(m, 10.0)
        sd = (spread or {}).get(m, 2.0)
        final = [float(mu + sd * z) for z in rng.standard_normal(5)]
        per_method[m] = {
            "per_checkpoint": [float(v + rng.normal()) for v in novice],
            "final": final,
            "final_episodes": _episodes(final),
            "heldout": [float(v + 1.0) for v in final],
            "sample_efficiency": {
                "episodes": 1,
                "rewards": {str(b): [float(v - 1.0) for v in final] for b in BUDGETS},
            },
            "retrain": [],
        }
    n0 = table[0]["steps"]
    n4 = table[4]["steps"]
    est: dict[str, Any] = {
        "seed": seed,
        "episode0_agent": {
            "episode": 0,
            "novice": rng.normal(size=n0).tolist(),
            "spar_h_cp4": rng.normal(size=n0).tolist(),
            "intervened": [bool(v) for v in rng.random(n0) < 0.3],
        },
        "episode4_executed": {
            "episode": 4,
            "novice": rng.normal(size=n4).tolist(),
            "spar_h_cp4": rng.normal(size=n4).tolist(),
            "intervened": [bool(v) for v in rng.random(n4) < 0.3],
        },
    }
    est["unfitted_agent"] = {**est["episode0_agent"], "episode": -1}
    est["unfitted_executed"] = {**est["episode4_executed"], "episode": -1}
    ceilings: dict[str, Any] = {
        name: {
            "final": [float(v + bonus) for v in novice],
            "heldout": [float(v + bonus) for v in novice],
            "labels": steps,
        }
        for name, bonus in (("overseer_alone", 30.0), ("bc_frozen", 10.0), ("bc_unfrozen", 12.0))
    }
    ceilings["episodes"] = 1
    return {
        "seed": seed,
        "overseer_model": "conservative",
        "novice_heldout": list(novice),
        "heldout_episodes": 1,
        "novice_episodes": _episodes(novice),
        "ceilings": ceilings,
        "river_seed": 100 + seed,
        "ic_seeds": [1, 2, 3, 4, 5],
        "ics": [],
        "hitl": {
            "episodes": table,
            "overall": {
                "steps": steps,
                "interventions": inter,
                "intervention_rate": inter / steps,
                "preferences": inter,
                "excluded_steps": 2,
            },
        },
        "novice": novice,
        "methods": per_method,
        "reward_estimates": est if "SPAR-H" in methods else None,
        "online": _online(seed, rng),
    }


def fake_config() -> dict[str, Any]:
    """A config block like run.py's."""
    return {
        "seeds": [0, 1, 2],
        "further_seeds": [3],
        "reserved_seeds": [190, 199],
        "quick": True,
        "online_window": 10,
        "intervals": "Student t 95 %",
        "paper_reference": {
            "field_second_half_rate_below": 0.23,
            "field_second_half_rate_source": "x",
        },
        "product_default": {"method": "SPAR-HA", "retrain": {"steps_per_epoch": 5, "lr": 3e-3}},
        "retrain": {"steps_per_epoch": 1, "lr": 3e-4},
        "settings": {"intervention_budgets": BUDGETS, "bc_steps": 5, "bc_lr": 3e-3},
        "notes": ["a note"],
    }
