"""What tiny data does to the product default: `python bench/data_floor.py` -> results/*.json.

One HITL episode of the shipped novice with the scripted overseer on river 11 (IC 0), cut
after its first n interventions (and, the issue's shape, the 8 steps ending at its first
intervention); the product default retrains the novice on each cut and the worker's full
gate judges the candidate against the novice. Beside each: the retrain's final KL from
the novice, the held-out interventions its early stopping had, the epoch it kept, and
whether the worker's floor (``PRODUCT_DEFAULT_MIN_INTERVENTIONS``) would have refused it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import torch

from bench.reporting import machine_context, write_results
from core.buffer import HitlBuffer, HitlStep
from core.learn.data_floor import usable_interventions
from core.learn.gate_settings import FULL_GATE
from core.learn.product_default import PRODUCT_DEFAULT_MIN_INTERVENTIONS, product_default
from core.learn.retrain import retrain
from core.learn.rollout import make_env_factory
from core.learn.validation_gate import ActiveEvalCache, run_gate
from core.model.checkpoint import load_checkpoint, save_checkpoint
from core.overseer.scripted import ScriptedOverseer
from core.runner import ScriptedDecider, fly_episode, sim_rig
from core.sim import RiverConfig, RiverEnv

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results" / "data_floor.json"
NOVICE = REPO / "core" / "model" / "novice" / "novice.pt"


def cuts(steps: list[HitlStep], counts: list[int]) -> dict[str, list[HitlStep]]:
    """The episode's shortest prefix holding each count of interventions, and the 8 steps
    ending at the first intervention."""
    at = [i for i, s in enumerate(steps) if s.intervened]
    out = {}
    if at:
        out["8 steps, 1 intervention"] = steps[max(0, at[0] - 7) : at[0] + 1]
    for n in counts:
        if n <= len(at):
            out[f"first {n} interventions"] = steps[: at[n - 1] + 1]
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Retrain on each cut, gate it, print and write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--river", type=int, default=11)
    parser.add_argument("--ic", type=int, default=0)
    parser.add_argument("--counts", default="1,3,5,10,15")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    novice = load_checkpoint(NOVICE)
    env = RiverEnv(RiverConfig(preset="medium", river_seed=args.river))
    rig = sim_rig(env, ScriptedDecider(ScriptedOverseer(seed=0), env), ic_seed=args.ic)
    summary = fly_episode(rig, novice.net)
    steps = list(summary.history)
    method, config = product_default()
    factory = make_env_factory(FULL_GATE.preset)
    cache: ActiveEvalCache = {}  # the novice flies once
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, cut in cuts(steps, [int(c) for c in args.counts.split(",")]).items():
            buffer = HitlBuffer([cut])
            candidate, stats = retrain(novice, buffer, method, config)
            path = Path(tmp) / "candidate.pt"
            sha = save_checkpoint(path, candidate.net, candidate.meta)
            assert novice.meta.sha256 is not None
            report = run_gate(
                candidate_path=path,
                candidate_sha256=sha,
                loss_per_epoch=stats.loss_per_epoch,
                active=novice.net,
                active_sha256=novice.meta.sha256,
                env_factory=factory,
                settings=FULL_GATE,
                cache=cache,
            )
            sim = report.simulated or {}
            n = usable_interventions(buffer)
            rows.append(
                {
                    "cut": name,
                    "steps": buffer.n_steps,
                    "interventions": n,
                    "refused_by_the_floor": n < PRODUCT_DEFAULT_MIN_INTERVENTIONS,
                    "kl_from_novice": stats.kl,
                    "holdout_steps": stats.holdout_steps,
                    "kept_epoch": stats.kept_epoch,
                    "gate_passed": report.passed,
                    "gate_failures": report.failures,
                    "gate_decision": sim.get("decision"),
                    "gate_episodes": sim.get("episodes"),
                    "candidate_mean_reward": (sim.get("candidate") or {}).get("mean_reward"),
                    "reference_mean_reward": (sim.get("active") or {}).get("mean_reward"),
                    "candidate_end_reasons": (sim.get("candidate") or {}).get("end_reasons"),
                }
            )
            r = rows[-1]
            print(
                f"{name}: {r['steps']} steps, {n} interventions,"
                f" refused {r['refused_by_the_floor']},"
                f" KL {r['kl_from_novice']:.3f}, held out {r['holdout_steps']}, kept epoch"
                f" {r['kept_epoch']}; gate {r['gate_decision']} after {r['gate_episodes']}:"
                f" {r['candidate_mean_reward']:.2f} vs {r['reference_mean_reward']:.2f}",
                flush=True,
            )
    results = {
        "context": machine_context(),
        "settings": {**vars(args), "out": str(args.out)},
        "floor": PRODUCT_DEFAULT_MIN_INTERVENTIONS,
        "episode": summary.to_dict(),
        "cuts": rows,
    }
    write_results(args.out, results)
    return results


if __name__ == "__main__":
    main()
