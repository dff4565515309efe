"""``spar pretrain``: train the novice with PPO and write its checkpoint and manifest."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated

import typer

DEFAULT_OUT = Path("core/model/novice/novice.pt")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def _check_out(out: Path) -> None:
    """Refuse an output path that cannot receive the checkpoint, before any training."""
    if out.suffix != ".pt":
        raise _fail(f"--out must name a .pt file, got {str(out)!r}")
    if out.is_dir():
        raise _fail(f"--out {str(out)!r} is a directory; give a file path ending in .pt")
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _fail(f"cannot create the output directory {str(parent)!r}: {e.strerror}") from None
    probe = parent / f".{out.name}.write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise _fail(f"cannot write to {str(parent)!r}: {e.strerror}") from None


def pretrain_command(
    out: Annotated[
        Path, typer.Option(help="checkpoint to write; the manifest goes beside it as .json")
    ] = DEFAULT_OUT,
    seed: Annotated[int, typer.Option(help="seed of torch, numpy and the environments")] = 0,
    iterations: Annotated[int, typer.Option(help="PPO iterations (upper bound)")] = 30,
    minutes: Annotated[
        float, typer.Option(help="wall-clock budget of the training loop, in minutes")
    ] = 7.0,
    episodes_per_iteration: Annotated[int, typer.Option(help="episodes per PPO iteration")] = 8,
    target_coverage: Annotated[
        float | None,
        typer.Option(help="stop early once the training coverage reaches this fraction"),
    ] = None,
    eval_ics: Annotated[
        int, typer.Option(help="how many of the 20 evaluation ICs to report (0: none)")
    ] = 20,
    max_steps: Annotated[
        int, typer.Option(help="episode step limit in training and evaluation")
    ] = 500,
    progress: Annotated[bool, typer.Option(help="show the progress bar")] = True,
) -> None:
    """Train a novice policy + reward head with PPO on training rivers (seeds disjoint
    from evaluation); evaluate it beside a random policy and the scripted overseer."""
    start = time.perf_counter()
    if seed < 0:
        raise _fail(f"--seed must be >= 0, got {seed}")
    if not 0 <= eval_ics <= 20:
        raise _fail(f"--eval-ics must be within [0, 20], got {eval_ics}")
    if max_steps < 1:
        raise _fail(f"--max-steps must be >= 1, got {max_steps}")
    from core.learn.novice_manifest import evaluate_novice, format_table, write_novice
    from core.learn.pretrain import PretrainConfig, PretrainConfigError, pretrain
    from core.learn.rollout import make_env_factory
    from core.learn.seeds import novice_eval_specs

    try:
        cfg = PretrainConfig(
            seed=seed,
            iterations=iterations,
            max_minutes=minutes,
            episodes_per_iteration=episodes_per_iteration,
            target_coverage=target_coverage,
            max_steps=max_steps,
        )
    except PretrainConfigError as e:
        raise _fail(str(e)) from None
    _check_out(out)
    command = (
        f"spar pretrain --out {out} --seed {seed} --iterations {iterations} "
        f"--minutes {minutes} --episodes-per-iteration {episodes_per_iteration} "
        + (f"--target-coverage {target_coverage} " if target_coverage is not None else "")
        + f"--eval-ics {eval_ics} --max-steps {max_steps}"
    )
    result = pretrain(cfg, progress=progress)
    typer.echo(
        f"trained {len(result.history)} iterations in {result.train_seconds:.1f} s "
        f"(stopped: {result.stop_reason})"
    )
    metrics = None
    if eval_ics > 0:
        specs = novice_eval_specs()[:eval_ics]
        factory = make_env_factory(cfg.preset, max_steps=max_steps)
        metrics = evaluate_novice(result.net, seed=seed, specs=specs, env_factory=factory)
        typer.echo(format_table(metrics))
    wall = time.perf_counter() - start
    try:
        manifest = write_novice(result, metrics, out, command=command, wall_seconds=wall)
    except OSError as e:
        raise _fail(f"cannot write {str(out)!r}: {e.strerror}") from None
    typer.echo(f"wall time {wall:.1f} s; wrote {out} and {manifest}")
