"""Login cost by kind of attempt: `python bench/auth.py` -> bench/results/auth.json.

A refused login must take as long for an unknown, disabled or password-less user as for
a real user with a wrong password (no username oracle, storage.users). Measures the
median wall time of ``authenticate`` for each kind on a fresh SQLite store, interleaved
(round-robin) so a busy moment of the shared machine hits every kind alike, and reports
each median relative to the wrong-password one.
"""

from __future__ import annotations

import contextlib
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.reporting import machine_context, write_results
from storage.db import make_engine, make_sessionmaker
from storage.errors import AuthError
from storage.migrate import upgrade
from storage.models import Role
from storage.users import authenticate, create_user, disable_user

RESULTS = Path(__file__).resolve().parent / "results" / "auth.json"
ROUNDS = 9
PASSWORD = "correct horse battery"
ATTEMPTS = {
    "right_password": ("rita", PASSWORD),
    "wrong_password": ("rita", "wrong horse battery"),
    "unknown_user": ("nobody", PASSWORD),
    "disabled_user": ("lock", PASSWORD),
    "passwordless_user": ("nopw", PASSWORD),
}


def main() -> dict[str, Any]:
    """Time every kind of attempt, print the medians and write the JSON."""
    with tempfile.TemporaryDirectory(prefix="spar-bench-auth-") as tmp:
        engine = make_engine(f"sqlite:///{tmp}/auth.db")
        upgrade(engine)
        times: dict[str, list[float]] = {kind: [] for kind in ATTEMPTS}
        with make_sessionmaker(engine)() as session:
            create_user(session, username="rita", role=Role.OVERSEER, password=PASSWORD)
            locked = create_user(session, username="lock", role=Role.OVERSEER, password=PASSWORD)
            disable_user(session, user_id=locked.id)
            create_user(session, username="nopw", role=Role.OVERSEER, password=None)
            for _ in range(ROUNDS):
                for kind, (username, password) in ATTEMPTS.items():
                    start = time.perf_counter()
                    with contextlib.suppress(AuthError):  # refusals are timed too
                        authenticate(session, username=username, password=password)
                    times[kind].append(time.perf_counter() - start)
        engine.dispose()
    medians = {kind: statistics.median(runs) for kind, runs in times.items()}
    reference = medians["wrong_password"]
    results = {
        "median_ms": {kind: round(m * 1000, 1) for kind, m in medians.items()},
        "relative_to_wrong_password": {k: round(m / reference, 3) for k, m in medians.items()},
        "runs_ms": {kind: [round(t * 1000, 1) for t in runs] for kind, runs in times.items()},
        "settings": {
            "rounds": ROUNDS,
            "order": "round-robin over the kinds",
            "hash": "argon2id, pwdlib defaults (m=65536 KiB, t=3, p=4)",
            "database": "SQLite, one session",
        },
        "machine": machine_context(),
    }
    for kind, m in medians.items():
        print(f"{kind:>18}: {m * 1000:7.1f} ms  ({m / reference:.2f} x wrong password)")
    write_results(RESULTS, results)
    return results


if __name__ == "__main__":
    main()
