"""Benchmarks stand on the product and its helpers, never on the test suite."""

from __future__ import annotations

import ast
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_no_benchmark_imports_from_tests():
    scripts = sorted(BENCH.rglob("*.py"))
    assert BENCH / "store.py" in scripts
    offenders = {
        str(path.relative_to(BENCH)): sorted(
            m for m in _imported_modules(path) if m == "tests" or m.startswith("tests.")
        )
        for path in scripts
    }
    assert {k: v for k, v in offenders.items() if v} == {}
    assert "storage.testing.pg_cluster" in _imported_modules(BENCH / "store.py")
