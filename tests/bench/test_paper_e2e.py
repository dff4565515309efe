"""`python -m bench.paper --quick` end to end: outputs, schema, byte-identical reruns."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
METHODS = ["SPAR-H", "SPAR-P", "SPAR-R", "SPAR-D", "IWR", "HG-DAgger", "COACH", "SPAR-HA"]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def _run(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bench.paper", "--quick", "--out", str(out), *extra],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=280,
    )


def test_quick_run_writes_report_and_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    res_a = _run(a, "--workers", "1")
    assert res_a.returncode == 0, res_a.stderr
    # A second run on two worker processes: scheduling must not change a single byte.
    res_b = _run(b, "--workers", "2")
    assert res_b.returncode == 0, res_b.stderr
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    assert (a / "report.md").read_text() == (b / "report.md").read_text()

    results = json.loads((a / "results.json").read_text())
    for key in ("table1", "per_checkpoint", "final", "online", "claims", "reward_estimates"):
        assert results[key], key
    assert results["methods"] == METHODS
    for m in METHODS:
        f = results["final"][m]
        assert {"mean", "std", "ci95"} <= set(f)
        assert len(f["rewards"]) == 1 and len(f["rewards"][0]) == 5
        assert len(results["per_checkpoint"][m]["mean"]) == 5
    t1 = results["table1"]["first_seed"]
    assert sum(e["steps"] for e in t1["episodes"]) == t1["overall"]["steps"]
    assert "wall" not in json.dumps(results)  # timing lives in timing.json only
    timing = json.loads((a / "timing.json").read_text())
    assert timing["wall_s"] > 0

    report = (a / "report.md").read_text()
    for png in (
        "per_checkpoint.png",
        "final.png",
        "reward_estimate_ep0_agent.png",
        "reward_estimate_ep4_executed.png",
        "online_intervention_rate.png",
        "online_trajectories.png",
    ):
        assert (a / png).stat().st_size > 1000
        assert f"({png})" in report
    assert "Do the paper's claims hold here?" in report
    assert "wall time" in res_a.stdout
    assert "paper protocol" in res_a.stderr  # the tqdm progress bar
