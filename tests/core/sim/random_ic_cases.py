"""The random-reset ICs that must not change when failed draws are redrawn.

``random_ics_before_redraw.json`` holds the IC each (preset, river, reset seed) drew
on the code before the redraw (its ``commit``): the ICs the committed paper results flew
and a spread over the presets. It was written by running this module on that commit::

    PYTHONPATH=. .venv/bin/python -m tests.core.sim.random_ic_cases

(re-running it on a later commit would only copy that commit's draws, so don't).
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np

from core.sim.env import RiverEnv

FIXTURE = Path(__file__).parent / "random_ics_before_redraw.json"
Case = tuple[str, int, int]  # preset, river seed, reset seed
Row = tuple[str, int, int, float, float, float, float]  # a case and its IC's x, y, z, yaw


def protocol_cases() -> list[Case]:
    """The reset seeds of the committed paper run (``bench.paper.protocol``): seeds 0-9
    ('ics' on rivers 100-109, 'heldout-ics' on 400-409) and the sweep's 190-199."""
    from bench.paper.seeding import stream_seed  # the generator's only use of bench

    def five(seed: int, river: int, stream: str) -> list[Case]:
        rng = np.random.default_rng(stream_seed(seed, stream))
        return [("medium", river, int(s)) for s in rng.integers(0, 2**31 - 1, size=5)]

    cases: list[Case] = []
    for seed in range(10):
        cases += five(seed, 100 + seed, "ics") + five(seed, 400 + seed, "heldout-ics")
    for seed in range(190, 200):
        cases += five(seed, 100 + seed, "ics")
    return cases


def spread_cases() -> list[Case]:
    """Reset seeds 0-9 on rivers 0-3 of every preset."""
    return [(p, r, s) for p in ("easy", "medium", "hard") for r in range(4) for s in range(10)]


@cache
def env_of(preset: str, river_seed: int) -> RiverEnv:
    """One environment per river (building the river is what costs)."""
    return RiverEnv(preset=preset, river_seed=river_seed)


def draw(case: Case) -> Row:
    """The IC ``env.reset(seed=...)`` draws now for ``case``."""
    preset, river_seed, reset_seed = case
    ic = env_of(preset, river_seed).reset(seed=reset_seed)[1]["ic"]
    return (preset, river_seed, reset_seed, ic.x, ic.y, ic.z, ic.yaw)


def load_fixture() -> list[Row]:
    """The stored rows (ICs drawn before the redraw existed)."""
    rows = json.loads(FIXTURE.read_text())["rows"]
    return [
        (str(p), int(r), int(s), float(x), float(y), float(z), float(w))
        for p, r, s, x, y, z, w in rows
    ]


def write_fixture() -> None:
    """Draw every case on the checked-out code and store the rows with its commit."""
    rows = [draw(c) for c in protocol_cases() + spread_cases()]
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    lines = ",\n".join(json.dumps(list(row)) for row in rows)
    FIXTURE.write_text(f'{{"commit": "{commit}", "rows": [\n{lines}\n]}}\n')
    print(f"{len(rows)} ICs from {commit} -> {FIXTURE}", file=sys.stderr)


if __name__ == "__main__":
    write_fixture()
