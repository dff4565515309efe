"""requirements.lock: it is the lock of pyproject.toml, and the test environment is it.

`.ci/lockfile.py` is what `make` runs before installing; these tests check its verdicts
on the real files and show each verdict failing on a deliberately wrong input.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import sys
import tomllib
from pathlib import Path
from types import ModuleType

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]


def _load_lockfile() -> ModuleType:
    # `.ci` is not a package name Python can import, so load the script by path.
    spec = importlib.util.spec_from_file_location("lockfile", ROOT / ".ci" / "lockfile.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


lockfile = _load_lockfile()


def project_requirements(pyproject: Path) -> list[Requirement]:
    """Every requirement a fresh install resolves: runtime, the dev extra, the backend."""
    data = tomllib.loads(pyproject.read_text())
    listed = [
        *data["project"]["dependencies"],
        *data["project"]["optional-dependencies"]["dev"],
        *data["build-system"]["requires"],
    ]
    return [Requirement(text) for text in listed]


def unsatisfied(pyproject: Path, lock: Path) -> list[str]:
    pins = lockfile.pins(lock.read_text())
    problems = []
    for req in project_requirements(pyproject):
        version = pins.get(lockfile.canonical_name(req.name))
        if version is None:
            problems.append(f"{req.name}: not in the lock")
        elif not req.specifier.contains(version, prereleases=True):
            problems.append(f"{req.name}: lock has {version}, pyproject asks {req.specifier}")
    return problems


@pytest.fixture
def copies(tmp_path: Path) -> tuple[Path, Path]:
    pyproject, lock = tmp_path / "pyproject.toml", tmp_path / "requirements.lock"
    shutil.copy(ROOT / "pyproject.toml", pyproject)
    shutil.copy(ROOT / "requirements.lock", lock)
    return pyproject, lock


def test_the_committed_lock_is_the_lock_of_pyproject():
    assert lockfile.stale_reason(ROOT / "pyproject.toml", ROOT / "requirements.lock") is None


def test_every_requirement_of_pyproject_is_pinned_by_the_lock_within_its_range():
    assert unsatisfied(ROOT / "pyproject.toml", ROOT / "requirements.lock") == []


def test_every_pin_is_exact_and_carries_a_hash():
    text = (ROOT / "requirements.lock").read_text()
    entries = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 1)[1])
    packages = [e for e in entries if not e.startswith("#")]
    assert len(packages) == len(lockfile.pins(text)) > 50
    for entry in packages:
        assert "==" in entry.splitlines()[0], entry.splitlines()[0]
        assert "--hash=sha256:" in entry, entry.splitlines()[0]


def test_the_cpu_torch_wheel_is_the_one_pinned():
    assert lockfile.pins((ROOT / "requirements.lock").read_text())["torch"] == "2.13.0+cpu"


def test_a_changed_requirement_makes_the_lock_stale_with_the_refresh_command(copies):
    pyproject, lock = copies
    pyproject.write_text(pyproject.read_text().replace('"tqdm>=4.66"', '"tqdm>=4.67"'))
    reason = lockfile.stale_reason(pyproject, lock)
    assert reason is not None and "make lock" in reason


def test_a_settings_only_edit_of_pyproject_keeps_the_lock_fresh(copies):
    pyproject, lock = copies
    pyproject.write_text(pyproject.read_text().replace("line-length = 100", "line-length = 99"))
    assert lockfile.stale_reason(pyproject, lock) is None


def test_a_lock_without_its_digest_line_is_refused_and_stamp_restores_it(copies):
    pyproject, lock = copies
    lines = lock.read_text().splitlines()
    lock.write_text("\n".join(ln for ln in lines if not ln.startswith("# pyproject")) + "\n")
    assert "records no pyproject digest" in (lockfile.stale_reason(pyproject, lock) or "")
    lockfile.stamp(pyproject, lock)
    assert lockfile.stale_reason(pyproject, lock) is None
    assert lock.read_text() == (ROOT / "requirements.lock").read_text()


def test_the_range_check_catches_a_pin_outside_pyproject(copies):
    pyproject, lock = copies
    lock.write_text(re.sub(r"(?m)^numpy==\S+", "numpy==1.0.0", lock.read_text()))
    assert unsatisfied(pyproject, lock) == ["numpy: lock has 1.0.0, pyproject asks <3,>=1.26"]


def test_the_test_environment_is_exactly_the_lock():
    installed = lockfile.freeze(sys.executable)
    locked = lockfile.pins((ROOT / "requirements.lock").read_text())
    assert lockfile.differences(installed, locked) == []


def test_differences_name_a_missing_an_extra_and_a_moved_package():
    locked = {"a": "1", "b": "2", "c": "3"}
    installed = {"a": "1", "b": "2.1", "d": "4"}
    assert lockfile.differences(installed, locked) == [
        "b: installed 2.1, lock 2",
        "c: installed -, lock 3",
        "d: installed 4, lock -",
    ]
