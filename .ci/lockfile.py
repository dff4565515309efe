#!/usr/bin/env python3
"""requirements.lock: is it the lock of this pyproject.toml, and is .venv exactly it?

pip-compile writes the lock (``make lock``); this script adds what pip-compile does not
record, a digest of the inputs the lock was resolved from, so that a pyproject.toml
changed without a refreshed lock fails before anything is installed. It runs on the
system Python (no third-party imports) because it must answer before .venv exists.

    python3 .ci/lockfile.py check             # the lock matches pyproject.toml (exit 1 if not)
    python3 .ci/lockfile.py stamp             # record pyproject.toml's digest in the lock
    python3 .ci/lockfile.py sync .venv/bin/python   # uninstall what the lock does not list,
                                                    # then fail unless `pip freeze` == lock
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"
LOCK = ROOT / "requirements.lock"
DIGEST_PREFIX = "# pyproject-inputs-sha256: "
REFRESH = "make lock"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def input_digest(pyproject: Path = PYPROJECT) -> str:
    """sha256 of what a resolver reads from pyproject.toml, and nothing else.

    Only the requirement lists and the Python range count, so editing ruff's or
    pytest's settings does not make the lock stale.
    """
    data = tomllib.loads(pyproject.read_text())
    project = data.get("project", {})
    inputs = {
        "requires-python": project.get("requires-python"),
        "dependencies": project.get("dependencies", []),
        "optional-dependencies": project.get("optional-dependencies", {}),
        "build-system": data.get("build-system", {}).get("requires", []),
    }
    canonical = json.dumps(inputs, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def recorded_digest(lock: Path = LOCK) -> str | None:
    for line in lock.read_text().splitlines():
        if line.startswith(DIGEST_PREFIX):
            return line[len(DIGEST_PREFIX) :].strip()
    return None


def canonical_name(name: str) -> str:
    """PEP 503 normalisation: pip freeze and pip-compile spell some names differently."""
    return re.sub(r"[-_.]+", "-", name).lower()


def pins(text: str) -> dict[str, str]:
    """name -> version of every ``name==version`` line of a lock or of ``pip freeze``."""
    found: dict[str, str] = {}
    for line in text.splitlines():
        match = _PIN.match(line.strip())
        if match:
            found[canonical_name(match.group(1))] = match.group(2)
    return found


def stale_reason(pyproject: Path = PYPROJECT, lock: Path = LOCK) -> str | None:
    """Why the lock is not the lock of pyproject.toml, or None when it is."""
    if not lock.exists():
        return f"{lock.name} is missing: run `{REFRESH}`"
    recorded = recorded_digest(lock)
    if recorded is None:
        return f"{lock.name} records no pyproject digest: run `{REFRESH}`"
    if recorded != input_digest(pyproject):
        return (
            f"{lock.name} is stale: the requirements in {pyproject.name} changed since it "
            f"was written; run `{REFRESH}` and commit both"
        )
    return None


def stamp(pyproject: Path = PYPROJECT, lock: Path = LOCK) -> None:
    """Write (or replace) the digest line just after pip-compile's header comment."""
    lines = [ln for ln in lock.read_text().splitlines() if not ln.startswith(DIGEST_PREFIX)]
    header_end = next((i for i, ln in enumerate(lines) if not ln.startswith("#")), len(lines))
    lines.insert(header_end, DIGEST_PREFIX + input_digest(pyproject))
    lock.write_text("\n".join(lines) + "\n")


def freeze(python: str) -> dict[str, str]:
    out = subprocess.run(
        [python, "-m", "pip", "freeze", "--all", "--exclude-editable"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return pins(out)


def differences(installed: dict[str, str], locked: dict[str, str]) -> list[str]:
    """One line per package whose installed version is not the lock's."""
    lines = []
    for name in sorted(set(installed) | set(locked)):
        have, want = installed.get(name), locked.get(name)
        if have != want:
            lines.append(f"{name}: installed {have or '-'}, lock {want or '-'}")
    return lines


def sync(python: str, lock: Path = LOCK) -> int:
    """Remove packages the lock does not list, then require freeze == lock exactly."""
    locked = pins(lock.read_text())
    extra = sorted(set(freeze(python)) - set(locked) - {"spar-console"})
    if extra:
        print(f"removing packages the lock does not list: {' '.join(extra)}")
        subprocess.run([python, "-m", "pip", "uninstall", "-q", "-y", *extra], check=True)
    diff = differences(freeze(python), locked)
    if diff:
        print("the environment is not the lock:\n  " + "\n  ".join(diff), file=sys.stderr)
        return 1
    return 0


def main(argv: list[str]) -> int:
    command = argv[1] if len(argv) > 1 else "check"
    if command == "check":
        reason = stale_reason()
        if reason:
            print(reason, file=sys.stderr)
            return 1
        return 0
    if command == "stamp":
        stamp()
        return 0
    if command == "sync" and len(argv) == 3:
        return sync(argv[2])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
