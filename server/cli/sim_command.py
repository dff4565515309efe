"""``spar sim``: fly one simulated episode and write its FPV video and top-down map."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from core.sim.errors import SimConfigError

FORMATS = ("mp4", "png")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def sim_command(
    preset: Annotated[str, typer.Option(help="River preset: easy, medium or hard.")] = "medium",
    seed: Annotated[int, typer.Option(help="River seed (>= 0).")] = 0,
    ic_seed: Annotated[int, typer.Option(help="Initial-condition seed (>= 0).")] = 0,
    policy: Annotated[str, typer.Option(help="random or scripted.")] = "scripted",
    max_steps: Annotated[int, typer.Option(help="Step limit (truncation).")] = 500,
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("runs/sim"),
    noise: Annotated[float, typer.Option(help="Perception noise severity 0..1.")] = 0.0,
    fmt: Annotated[str, typer.Option("--format", help="mp4 or png (frame strip).")] = "mp4",
    fps: Annotated[int, typer.Option(help="Video frame rate.")] = 10,
) -> None:
    """Run one episode and write fpv.mp4 (or fpv.png), topdown.png and summary.json."""
    from core.sim.presets import PRESETS
    from core.sim.rollout import POLICIES

    if preset not in PRESETS:
        raise _fail(f"unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    if seed < 0 or ic_seed < 0:
        raise _fail(f"seeds must be >= 0, got --seed {seed} --ic-seed {ic_seed}")
    if policy not in POLICIES:
        raise _fail(f"unknown policy {policy!r}; choose one of: {', '.join(POLICIES)}")
    if fmt not in FORMATS:
        raise _fail(f"unknown format {fmt!r}; choose one of: {', '.join(FORMATS)}")
    if not 1 <= fps <= 120:
        raise _fail(f"--fps must be within 1..120, got {fps}")

    from core.sim import RiverConfig, RiverEnv
    from core.sim.episode_media import write_mp4, write_png_strip, write_topdown
    from core.sim.rollout import make_policy, run_episode

    try:
        cfg = RiverConfig(
            preset=preset, river_seed=seed, max_steps=max_steps, perception_noise=noise
        )
    except SimConfigError as exc:
        raise _fail(str(exc)) from None
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _fail(f"cannot create output directory {out}: {exc}") from None
    env = RiverEnv(cfg, render_mode="rgb_array")
    rec = run_episode(env, make_policy(policy, env, ic_seed), ic_seed=ic_seed)

    written: list[Path] = []
    if fmt == "mp4":
        try:
            written.append(write_mp4(rec.frames, out / "fpv.mp4", fps=fps))
        except Exception as exc:  # ffmpeg missing or broken: fall back to stills
            typer.echo(f"warning: MP4 encoding failed ({exc}); writing a PNG strip", err=True)
            written.append(write_png_strip(rec.frames, out / "fpv.png"))
    else:
        written.append(write_png_strip(rec.frames, out / "fpv.png"))
    title = (
        f"{preset} river seed {seed}, IC seed {ic_seed}, {policy} policy: "
        f"{rec.steps} steps, reward {rec.total_reward:.0f}, {rec.end_reason}"
    )
    written.append(
        write_topdown(env.river, [p[:2] for p in rec.trajectory], out / "topdown.png", title)
    )
    summary = {
        "preset": preset,
        "river_seed": seed,
        "ic_seed": ic_seed,
        "policy": policy,
        "noise": noise,
        "steps": rec.steps,
        "reward": rec.total_reward,
        "segments_covered": rec.segments_covered,
        "n_segments": rec.n_segments,
        "coverage": rec.coverage,
        "end_reason": str(rec.end_reason),
    }
    summary_path = out / "summary.json"
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    written.append(summary_path)

    typer.echo(
        f"steps {rec.steps}  reward {rec.total_reward:.0f}  "
        f"coverage {rec.coverage:.1%} ({rec.segments_covered}/{rec.n_segments} segments)  "
        f"end {rec.end_reason}"
    )
    for path in written:
        typer.echo(f"wrote {path}")
