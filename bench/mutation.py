"""Mutation testing of the modules where a silent bug costs most: `make mutation`.

Each listed module is mutated by mutmut (3.x) in a scratch directory of its own,
``build/mutation/<module>/`` (symlinks to the sources and tests, and a pyproject.toml
whose ``[tool.mutmut]`` table mutates that module only and runs only that module's own
test files), so a mutant is judged by the tests written for its module, and a run costs
minutes rather than the whole suite per mutant. Storage tests run on SQLite only: a
throwaway PostgreSQL cluster per mutant would dominate the time, and the SQL under test
is the same (the PostgreSQL side is covered by the normal suite).

Not in CI: about half an hour on 2 cores. Run it niced (the Makefile does: ``nice -n 19``).

    python bench/mutation.py                      # every module
    python bench/mutation.py storage/users.py     # one module (the others keep their results)
    python bench/mutation.py --jobs 2
    python bench/mutation.py --report             # rewrite the results from the last runs

Writes ``bench/results/mutation.json`` (every mutant's status) and
``bench/results/mutation.md`` (score per module, each survivor with its diff and, for an
equivalent mutant, the one-line reason from ``EQUIVALENT``). A survivor that is not
listed there is reported as a gap in the tests, and the module's score counts it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.mutation_equivalents import EQUIVALENT
from bench.reporting import machine_context, write_results

REPO = Path(__file__).resolve().parent.parent
SCRATCH = REPO / "build" / "mutation"
RESULTS_JSON = REPO / "bench" / "results" / "mutation.json"
RESULTS_MD = REPO / "bench" / "results" / "mutation.md"
TARGET_KILLED = 0.90
LINKED = ("core", "storage", "server", "bench", "tests")

# module -> the test files that are its own (they mirror the package).
MODULES: dict[str, tuple[str, ...]] = {
    "core/actions.py": ("tests/core/test_actions.py",),
    "core/learn/losses.py": ("tests/core/learn/test_losses.py",),
    "core/learn/retrain.py": ("tests/core/learn/test_retrain.py",),
    "core/learn/retrain_types.py": ("tests/core/learn/test_retrain.py",),
    "core/learn/holdout.py": (
        "tests/core/learn/test_retrain.py",
        "tests/core/learn/test_product_default.py",
    ),
    "core/buffer.py": ("tests/core/test_buffer.py",),
    "storage/recorder.py": ("tests/storage/test_recorder.py",),
    "storage/relabels.py": ("tests/storage/test_relabels.py",),
    "storage/checkpoints.py": ("tests/storage/test_checkpoints.py",),
    "storage/users.py": ("tests/storage/test_users.py",),
    "storage/dataset.py": ("tests/storage/test_dataset.py",),
}
# mutmut runs the clean tests in its own process and then forks one child per mutant.
# Once torch has used an OpenMP thread team, a forked child that enters a parallel
# kernel (log_softmax, ...) waits forever at the team's barrier for threads it does not
# have: every mutant reached that way "timed out". One thread has no team to wait for,
# and on tensors this small it is also the faster setting (see core/learn/retrain.py).
SINGLE_THREADED = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
# mutmut's exit codes -> what they mean for a mutant (its stats.status_by_exit_code).
DETECTED = {"killed", "timeout", "caught by type check", "segfault"}


@dataclass(frozen=True)
class ModuleResult:
    """One module's mutants by status, and its survivors."""

    module: str
    statuses: dict[str, str]  # mutant name -> status
    seconds: float

    @property
    def checked(self) -> dict[str, str]:
        """The mutants a run has judged (an interrupted run leaves some 'not checked')."""
        return {k: s for k, s in self.statuses.items() if s != "not checked"}

    @property
    def survivors(self) -> list[str]:
        return sorted(k for k, s in self.checked.items() if s not in DETECTED)

    @property
    def equivalent(self) -> list[str]:
        return [k for k in self.survivors if k in EQUIVALENT]

    @property
    def killed_fraction(self) -> float:
        """Detected over the checked mutants that can change behaviour."""
        judged = len(self.checked) - len(self.equivalent)
        detected = sum(s in DETECTED for s in self.checked.values())
        return detected / judged if judged else 1.0

    @property
    def killed_without_timeouts(self) -> float:
        """As ``killed_fraction`` but a timeout counts as not detected (the strict view:
        on a loaded machine a slow mutant can hit the wall-clock limit)."""
        judged = len(self.checked) - len(self.equivalent)
        detected = sum(s in DETECTED - {"timeout"} for s in self.checked.values())
        return detected / judged if judged else 1.0

    @property
    def complete(self) -> bool:
        return len(self.checked) == len(self.statuses)

    def to_dict(self) -> dict[str, Any]:
        return {
            "module": self.module,
            "tests": list(MODULES[self.module]),
            "mutants": len(self.statuses),
            "checked": len(self.checked),
            "complete": self.complete,
            "by_status": dict(sorted(Counter(self.statuses.values()).items())),
            "equivalent": len(self.equivalent),
            "killed_fraction": round(self.killed_fraction, 4),
            "killed_without_timeouts": round(self.killed_without_timeouts, 4),
            "meets_target": self.complete and self.killed_fraction >= TARGET_KILLED,
            "seconds": round(self.seconds, 1),
            "survivors": {k: EQUIVALENT.get(k) for k in self.survivors},
        }


def _scratch_name(module: str) -> str:
    return module.removesuffix(".py").replace("/", ".")


def _pyproject(module: str) -> str:
    """The project's pytest settings plus a [tool.mutmut] table for this module alone."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    pytest_options = project["tool"]["pytest"]["ini_options"]
    lines = ["[tool.pytest.ini_options]"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in pytest_options.items()]
    mutmut = {
        "source_paths": ["core", "storage"],
        "only_mutate": [module],
        "also_copy": ["server", "bench"],
        "pytest_add_cli_args": ["-p", "no:cacheprovider", "-m", "not postgres", "-q"],
        "pytest_add_cli_args_test_selection": list(MODULES[module]),
        # mutmut's wall-clock limit is (the covering tests' clean time + 1 s) times this:
        # generous, because a nice -n 19 run on shared cores can be starved for a while,
        # yet a mutant that really hangs costs minutes, not an hour.
        "timeout_multiplier": 20.0,
    }
    lines += ["", "[tool.mutmut]"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in mutmut.items()]
    return "\n".join(lines) + "\n"


def _prepare(module: str) -> Path:
    work = SCRATCH / _scratch_name(module)
    work.mkdir(parents=True, exist_ok=True)
    for name in LINKED:
        link = work / name
        if not link.is_symlink():
            link.symlink_to(REPO / name, target_is_directory=True)
    (work / "pyproject.toml").write_text(_pyproject(module))
    return work


def run_module(module: str, *, jobs: int, fresh: bool) -> ModuleResult:
    """mutmut over one module in its scratch directory; its statuses from mutmut's files."""
    work = _prepare(module)
    if fresh:
        shutil.rmtree(work / "mutants", ignore_errors=True)
    mutmut = Path(sys.executable).with_name("mutmut")
    start = time.perf_counter()
    # stdout is mutmut's progress spinner: kept in a log beside the mutants.
    with (work / "mutmut.log").open("w") as log:
        proc = subprocess.run(
            [str(mutmut), "run", "--max-children", str(jobs)],
            cwd=work,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **SINGLE_THREADED},
        )
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        tail = (work / "mutmut.log").read_text()[-3000:]
        raise SystemExit(f"mutmut failed on {module} ({proc.returncode}):\n{tail}")
    (work / "seconds").write_text(f"{seconds:.1f}\n")
    return read_module(module)


def read_module(module: str) -> ModuleResult:
    """A module's statuses as its last mutmut run left them in the scratch directory."""
    from mutmut.stats import status_by_exit_code

    work = SCRATCH / _scratch_name(module)
    meta_path = work / "mutants" / f"{module}.meta"
    if not meta_path.exists():
        raise SystemExit(f"{module} has not been mutated yet: run `make mutation MODULES={module}`")
    meta = json.loads(meta_path.read_text())
    statuses = {k: status_by_exit_code[v] for k, v in meta["exit_code_by_key"].items()}
    seconds_file = work / "seconds"
    seconds = float(seconds_file.read_text()) if seconds_file.exists() else float("nan")
    return ModuleResult(module, statuses, seconds)


def _diff(module: str, mutant: str) -> str:
    """mutmut's diff of one mutant (the changed lines only)."""
    mutmut = Path(sys.executable).with_name("mutmut")
    out = subprocess.run(
        [str(mutmut), "show", mutant],
        cwd=SCRATCH / _scratch_name(module),
        capture_output=True,
        text=True,
    ).stdout
    changed = [
        line
        for line in out.splitlines()
        if line[:1] in "+-" and not line.startswith(("+++", "---"))
    ]
    return " / ".join(line.strip() for line in changed)[:300]


def write_markdown(results: dict[str, dict[str, Any]]) -> None:
    """The per-module scores and every survivor (with its reason when equivalent)."""
    lines = [
        "# Mutation testing",
        "",
        "Computed by `bench/mutation.py` (`make mutation`); mutmut over each module with that",
        "module's own tests (SQLite for the store). Score = detected (killed, timed out or",
        "caught by the type checker) over the checked mutants, leaving out those listed as",
        "equivalent; the strict score counts a timeout as not detected. A module whose run",
        "was cut short shows how many of its mutants were checked and cannot meet the target.",
        f"Target: at least {TARGET_KILLED:.0%} per module.",
        "",
        "| module | tests | mutants | checked | detected | timeouts | equivalent |"
        " not detected | score | strict | target |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for module, r in results.items():
        by = r["by_status"]
        detected = sum(n for s, n in by.items() if s in DETECTED)
        gaps = len(r["survivors"]) - r["equivalent"]
        target = "met" if r["meets_target"] else ("NOT met" if r["complete"] else "run incomplete")
        lines.append(
            f"| `{module}` | {', '.join(f'`{t}`' for t in r['tests'])} | {r['mutants']} |"
            f" {r['checked']} | {detected} | {by.get('timeout', 0)} | {r['equivalent']} |"
            f" {gaps} | {r['killed_fraction']:.1%} | {r['killed_without_timeouts']:.1%} |"
            f" {target} |"
        )
    missing = [m for m in MODULES if m not in results]
    if missing:
        lines += ["", f"Not run yet: {', '.join(f'`{m}`' for m in missing)}."]
    for module, r in results.items():
        if not r["survivors"]:
            continue
        lines += ["", f"## Survivors in `{module}`", ""]
        for mutant, reason in r["survivors"].items():
            verdict = f"equivalent: {reason}" if reason else "**not detected** (a test gap)"
            lines.append(f"- `{mutant}` ({verdict}): `{r['diffs'].get(mutant, '')}`")
    RESULTS_MD.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the modules asked for (default: all), merge into the results, write JSON + MD."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"subset of: {', '.join(MODULES)}")
    parser.add_argument("--jobs", type=int, default=1, help="mutants tested at once")
    parser.add_argument("--fresh", action="store_true", help="forget mutmut's cached results")
    parser.add_argument(
        "--report", action="store_true", help="only rewrite the results from the last runs"
    )
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"not a listed module: {unknown}; choose from {list(MODULES)}")
    results: dict[str, dict[str, Any]] = {}
    before = json.loads(RESULTS_JSON.read_text()) if RESULTS_JSON.exists() else {}
    for module in args.modules or list(MODULES):
        if not args.report:
            print(f"mutating {module} ...", flush=True)
            run_module(module, jobs=args.jobs, fresh=args.fresh)
        r = read_module(module)
        entry = r.to_dict()
        # A mutant's diff does not change between runs: reuse the ones already written.
        known = before.get("modules", {}).get(module, {}).get("diffs", {})
        entry["diffs"] = {k: known.get(k) or _diff(module, k) for k in r.survivors}
        results[module] = entry
        print(
            f"  {len(r.checked)}/{len(r.statuses)} mutants checked,"
            f" {r.killed_fraction:.1%} detected"
            f" ({len(r.equivalent)} equivalent, {len(r.survivors) - len(r.equivalent)} gaps)"
            f" in {r.seconds:.0f} s",
            flush=True,
        )
    # Modules not run this time keep the result they had (several runs may share the file).
    previous = json.loads(RESULTS_JSON.read_text()) if RESULTS_JSON.exists() else {}
    results = {**previous.get("modules", {}), **results}
    ordered = {m: results[m] for m in MODULES if m in results}
    out = {
        "target_killed_fraction": TARGET_KILLED,
        "all_meet_target": all(r["meets_target"] for r in ordered.values())
        and len(ordered) == len(MODULES),
        "not_run": [m for m in MODULES if m not in ordered],
        "modules": ordered,
        "machine": machine_context(),
    }
    write_results(RESULTS_JSON, out)
    write_markdown(ordered)
    return out


if __name__ == "__main__":
    main()
