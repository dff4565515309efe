"""Synthetic raw seed records in the protocol's format, for analysis/report/figure tests."""

from __future__ import annotations

from typing import Any

import numpy as np

ALL_METHODS = ["SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR", "HG-DAgger", "COACH"]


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
        "spar_h": arm(0.1),
        "novice": arm(0.4),
    }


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
            "retrain": [],
        }
    n0 = table[0]["steps"]
    n4 = table[4]["steps"]
    est = {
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
    return {
        "seed": seed,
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
    return {"seeds": [0, 1, 2], "quick": True, "online_window": 10, "notes": ["a note"]}
