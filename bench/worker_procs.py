"""`spar worker` processes for the benchmarks, started as a deployment starts them (the
CLI, its own data directory, the database URL), so a figure includes what crossing
processes costs."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# Small jobs for a queue's throughput rather than the gate's cost: a 2-episode gate and a
# floor of one intervention.
SMALL_JOB_WORKER = ("--gate-rivers", "1", "--gate-ics", "2", "--min-interventions", "1")


def spawn_worker(db_url: str, data_dir: Path, name: str, *extra: str) -> subprocess.Popen[bytes]:
    """`spar worker` on the store at ``db_url`` with its defaults (one torch thread, idle
    poll, the full gate) and the options in ``extra``; stdout and stderr piped."""
    data_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(REPO), "SPAR_DATA_DIR": str(data_dir)}
    argv = [sys.executable, "-m", "server.cli.main", "worker", "--url", db_url, "--name", name]
    return subprocess.Popen(
        [*argv, *extra], env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def wait_ready(proc: subprocess.Popen[bytes], timeout_s: float = 600) -> None:
    """Until the worker said it is ready (torch warmed up, the gate's reference flown);
    ``RuntimeError`` with its stderr's tail if it exits first or never says so."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline().decode()
        if line.startswith("worker ") and "ready" in line:
            return
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            raise RuntimeError(f"worker exited: {err[-2000:]}")
    raise RuntimeError(f"the worker did not get ready in {timeout_s:.0f} s")


def stop_worker(proc: subprocess.Popen[bytes], grace_s: float = 60) -> None:
    """SIGTERM (the worker finishes its step and exits); killed when it does not in time
    (a gate's flights on loaded cores can outlast the grace)."""
    proc.terminate()
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=grace_s)
