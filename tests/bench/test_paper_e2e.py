"""`python -m bench.paper --quick` end to end: outputs, schema, byte-identical reruns."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
METHODS = [
    "SPAR-H",
    "SPAR-P",
    "SPAR-R",
    "SPAR-D",
    "IWR",
    "HG-DAgger",
    "COACH",
    "SPAR-HA",
    "SPAR-Q",
]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _run(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bench.paper", "--quick", "--out", str(out), *extra],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_quick_run_writes_report_and_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    # The sweep first (two methods keep it short): the protocol run reads its sweep.json.
    sweep = _run(a, "--sweep", "--methods", "IWR,default", "--workers", "1")
    assert sweep.returncode == 0, sweep.stderr
    assert "product default choice" in sweep.stdout
    swept = json.loads((a / "sweep.json").read_text())
    assert swept["seeds"] == [190] and swept["choice"]["method"] == "SPAR-Q"
    assert (a / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    b.mkdir()
    (b / "sweep.json").write_bytes((a / "sweep.json").read_bytes())
    res_a = _run(a, "--workers", "1", "--save-raw", str(tmp_path / "raw.pkl"))
    assert res_a.returncode == 0, res_a.stderr
    # A second run on two worker processes: scheduling must not change a single byte.
    res_b = _run(b, "--workers", "2")
    assert res_b.returncode == 0, res_b.stderr
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    assert (a / "report.md").read_text() == (b / "report.md").read_text()
    # Re-rendering the saved records writes the same results.
    c = tmp_path / "c"
    c.mkdir()
    (c / "sweep.json").write_bytes((a / "sweep.json").read_bytes())
    res_c = _run(c, "--from-raw", str(tmp_path / "raw.pkl"))
    assert res_c.returncode == 0, res_c.stderr
    assert (c / "results.json").read_bytes() == (a / "results.json").read_bytes()

    results = json.loads((a / "results.json").read_text())
    assert results["methods"] == METHODS
    assert results["config"]["product_default"]["method"] == "SPAR-Q"
    # The product protocol (issue 19) ran its arms and checked its choice.
    assert set(results["product"]["reported"]["arms"]) == {"off", "Q1", "Q2", "Q3"}
    assert results["product"]["further"]["labels_per_seed"]
    assert "Product protocol" in (a / "report.md").read_text()
    assert results["sweep"]["seeds_disjoint"] and results["further"]
    assert sorted(results["by_overseer"]) == ["attentive", "conservative"]  # keys are sorted
    for g in results["by_overseer"].values():
        for key in ("table1", "per_checkpoint", "final", "claims", "reward_estimates"):
            assert g[key], key
        for key in ("heldout", "ceilings", "sample_efficiency", "default_at_budget"):
            assert g[key], key
        assert g["sample_efficiency"]["episodes"] == g["default_at_budget"]["episodes"] == 1
        for m in METHODS:
            f = g["final"][m]
            assert {"mean", "std", "ci95"} <= set(f)
            assert len(f["rewards"]) == 1 and len(f["rewards"][0]) == 5
            assert len(g["per_checkpoint"][m]["mean"]) == 5
        t1 = g["table1"]["first_seed"]
        assert sum(e["steps"] for e in t1["episodes"]) == t1["overall"]["steps"]
        assert {c["verdict"] for c in g["claims"]} <= {
            "holds",
            "does not hold",
            "inconclusive",
            "not tested",
        }
    # The paper's method in the sweep also ran at its best swept budget, beside its literal.
    best = results["config"]["best_budgets"]
    assert set(best) == {"IWR"}
    at_best = results["by_overseer"]["conservative"]["at_best"]
    assert at_best["methods"] == ["IWR"] and at_best["budgets"]["IWR"] == best["IWR"]
    assert results["by_overseer"]["attentive"]["at_best"] is None  # the sweep's model only
    assert set(results["online"]["by_overseer"]) == {"conservative", "attentive"}
    assert {a["id"].split("_")[0] for a in results["acceptance"]} == {"default", "online"}
    assert "wall" not in json.dumps(results)  # timing lives in timing.json only
    timing = json.loads((a / "timing.json").read_text())
    assert timing["wall_s"] > 0 and timing["cpu_s"] > 0

    report = (a / "report.md").read_text()
    pngs = sorted(p.name for p in a.glob("*.png"))
    assert len(pngs) == 1 + 2 * 5 + 2 * 2  # sweep; per model 5; online 2 per model
    for png in pngs:
        assert (a / png).read_bytes()[:4] == b"\x89PNG"
        assert f"({png})" in report
    for heading in (
        "Acceptance targets of the product default",
        "Do the paper's claims hold here?",
        "Diagnosis: the update-budget sweep",
        "What made learning work here",
        "Further seeds",
        "The paper's methods at their best swept update budget",
    ):
        assert heading in report
    assert "wall time" in res_a.stdout
    assert "paper protocol" in res_a.stderr  # the tqdm progress bar
