"""``spar bench``: run the benchmarks that live in the source checkout's ``bench/`` folder.

The product never imports ``bench/`` (ARCHITECTURE.md), so each benchmark runs as a child
process of the interpreter running ``spar``, with the checkout as working directory, and
its exit code becomes ours. Arguments are passed through untouched: the benchmark's own
parser validates them before any work starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import typer

bench_app = typer.Typer(
    name="bench",
    help="Benchmarks and the paper protocol (needs the source checkout).",
    no_args_is_help=True,
)

# The checkout root is two levels above this file (server/cli/bench_command.py); an
# editable install keeps it there, a wheel install has no bench/ beside it.
_CHECKOUT_ROOT = Path(__file__).resolve().parents[2]
CALLER_CWD_ENV = "SPAR_CALLER_CWD"


def find_bench_script(root: Path, module: str) -> Path:
    """The ``bench`` module file for ``module`` (e.g. ``bench.paper``) under ``root``.

    Raises ``FileNotFoundError`` with a message saying where it looked.
    """
    package_dir = root.joinpath(*module.split("."))
    entry = package_dir / "__main__.py"
    if not entry.is_file():
        raise FileNotFoundError(
            f"{module} not found: expected {entry}. `spar bench` runs from a source "
            "checkout of the SPAR console (git clone + `pip install -e .`); the bench/ "
            "folder is not part of an installed package."
        )
    return entry


def run_bench_module(module: str, args: list[str], root: Path | None = None) -> int:
    """Run ``python -m <module> <args>`` in ``root`` (the checkout) and return its exit code."""
    root = _CHECKOUT_ROOT if root is None else root
    find_bench_script(root, module)
    # The child runs in the checkout; relative paths on the command line still mean the
    # caller's directory, which the benchmark reads from this variable.
    env = {**os.environ, CALLER_CWD_ENV: os.getcwd()}
    completed = subprocess.run(
        [sys.executable, "-m", module, *args], cwd=root, env=env, check=False
    )
    return completed.returncode


@bench_app.command(
    "paper",
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    # --help goes to the protocol script, whose parser documents every option.
    add_help_option=False,
)
def paper(ctx: typer.Context) -> None:
    """Run the paper's simulated protocol (bench/paper); all options go to the script."""
    try:
        code = run_bench_module("bench.paper", list(ctx.args))
    except FileNotFoundError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    raise typer.Exit(code=code)
