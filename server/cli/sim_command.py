"""``spar sim``: fly one simulated episode and write its FPV video and top-down map.

Besides the simulator's own pilots (``random``, ``scripted``) it flies a learned
policy (the shipped ``novice`` or any ``--checkpoint``), optionally under the scripted
overseer: the HITL loop as a new user first sees it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from core.sim.errors import SimConfigError

if TYPE_CHECKING:
    from core.learn.demo_flight import Caption, DemoFlight
    from core.model import RiverNet
    from core.runner import Rig
    from core.sim import RiverEnv

FORMATS = ("mp4", "png")
LEARNED = "novice"  # the shipped novice; --checkpoint flies any other RiverNet
CHECKPOINT_POLICY = "checkpoint"  # the policy name recorded for --checkpoint
OVERSEERS = ("none", "scripted")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def sim_command(
    preset: Annotated[str, typer.Option(help="River preset: easy, medium or hard.")] = "medium",
    seed: Annotated[int, typer.Option(help="River seed (>= 0).")] = 0,
    ic_seed: Annotated[int, typer.Option(help="Initial-condition seed (>= 0).")] = 0,
    policy: Annotated[
        str | None,
        typer.Option(help="random, scripted or novice (default scripted, or --checkpoint's)."),
    ] = None,
    checkpoint: Annotated[
        Path | None, typer.Option(help="Fly this RiverNet checkpoint (a learned policy).")
    ] = None,
    overseer: Annotated[
        str, typer.Option(help="none, or scripted: it approves or overrides each proposal.")
    ] = "none",
    greedy: Annotated[
        bool, typer.Option("--greedy", help="Learned policy: argmax instead of sampling.")
    ] = False,
    max_steps: Annotated[int, typer.Option(help="Step limit (truncation).")] = 500,
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("runs/sim"),
    noise: Annotated[float, typer.Option(help="Perception noise severity 0..1.")] = 0.0,
    fmt: Annotated[str, typer.Option("--format", help="mp4 or png (frame strip).")] = "mp4",
    fps: Annotated[int, typer.Option(help="Video frame rate.")] = 10,
) -> None:
    """Run one episode and write fpv.mp4 (or fpv.png), topdown.png and summary.json."""
    from core.learn.demo_flight import PILOTS
    from core.sim.presets import PRESETS

    if preset not in PRESETS:
        raise _fail(f"unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    if seed < 0 or ic_seed < 0:
        raise _fail(f"seeds must be >= 0, got --seed {seed} --ic-seed {ic_seed}")
    if policy is not None and policy not in (*PILOTS, LEARNED):
        raise _fail(f"unknown policy {policy!r}; choose one of: {', '.join((*PILOTS, LEARNED))}")
    if checkpoint is not None and policy is not None:
        raise _fail(f"--checkpoint is the policy to fly; drop --policy {policy}")
    if checkpoint is not None:
        policy = CHECKPOINT_POLICY
    policy = policy or "scripted"
    learned = policy in (LEARNED, CHECKPOINT_POLICY)
    if overseer not in OVERSEERS:
        raise _fail(f"unknown overseer {overseer!r}; choose one of: {', '.join(OVERSEERS)}")
    if overseer != "none" and not learned:
        raise _fail(
            f"--overseer {overseer} supervises a learned policy; use --policy {LEARNED} or "
            f"--checkpoint PATH, not --policy {policy}"
        )
    if greedy and not learned:
        raise _fail(f"--greedy applies to a learned policy, not --policy {policy}")
    if fmt not in FORMATS:
        raise _fail(f"unknown format {fmt!r}; choose one of: {', '.join(FORMATS)}")
    if not 1 <= fps <= 120:
        raise _fail(f"--fps must be within 1..120, got {fps}")

    from core.sim import RiverConfig, RiverEnv
    from core.sim.episode_media import write_mp4, write_png_strip, write_topdown

    # Load the policy before flying or writing anything: a bad file must cost nothing.
    net, sha256 = _load_learned(checkpoint) if learned else (None, None)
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
    overrides: list[bool] | None = None
    hitl: dict[str, Any] = {}
    if net is None:
        flight = _fly_pilot(env, policy, ic_seed=ic_seed)
    else:
        flight, overrides, hitl = _fly_learned(env, net, overseer, ic_seed=ic_seed, greedy=greedy)
        where = str(checkpoint) if checkpoint else None
        hitl = {"checkpoint": where, "checkpoint_sha256": sha256, **hitl}
        if overseer == "none":
            overrides = None  # nobody decided: the plain trajectory map

    written: list[Path] = []
    if fmt == "mp4":
        try:
            written.append(write_mp4(flight.frames, out / "fpv.mp4", fps=fps))
        except Exception as exc:  # ffmpeg missing or broken: fall back to stills
            typer.echo(f"warning: MP4 encoding failed ({exc}); writing a PNG strip", err=True)
            written.append(write_png_strip(flight.frames, out / "fpv.png"))
    else:
        written.append(write_png_strip(flight.frames, out / "fpv.png"))
    episode = flight.episode
    who = f"{policy} policy" + (f" + {overseer} overseer" if overseer != "none" else "")
    title = (
        f"{preset} river seed {seed}, IC seed {ic_seed}, {who}: "
        f"{episode.steps} steps, reward {episode.total_reward:.0f}, {episode.end_reason}"
    )
    if overrides is not None:
        title += f", {sum(overrides)} overrides"
    written.append(
        write_topdown(
            env.river,
            [p[:2] for p in flight.trajectory],
            out / "topdown.png",
            title,
            overrides=overrides,
        )
    )
    summary = {
        "preset": preset,
        "river_seed": seed,
        "ic_seed": ic_seed,
        "policy": policy,
        "noise": noise,
        "steps": episode.steps,
        "reward": episode.total_reward,
        "segments_covered": episode.segments_covered,
        "n_segments": episode.n_segments,
        "coverage": episode.coverage,
        "end_reason": str(episode.end_reason),
        **hitl,
    }
    summary_path = out / "summary.json"
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    written.append(summary_path)

    typer.echo(
        f"steps {episode.steps}  reward {episode.total_reward:.0f}  "
        f"coverage {episode.coverage:.1%} "
        f"({episode.segments_covered}/{episode.n_segments} segments)  "
        f"end {episode.end_reason}"
        + (
            f"  interventions {hitl['interventions']} ({hitl['intervention_rate']:.1%})"
            if hitl
            else ""
        )
    )
    for path in written:
        typer.echo(f"wrote {path}")


def _load_learned(checkpoint: Path | None) -> tuple[RiverNet, str | None]:
    """The net to fly (``checkpoint``'s, else the novice) and its sha256; a bad file exits 2."""
    from core.model.checkpoint import CheckpointError, load_checkpoint
    from core.model.novice import load_novice

    try:
        loaded = load_checkpoint(checkpoint) if checkpoint is not None else load_novice()
    except CheckpointError as exc:
        raise _fail(str(exc)) from None
    return loaded.net, loaded.meta.sha256


def _fly_pilot(env: RiverEnv, pilot: str, *, ic_seed: int) -> DemoFlight:
    """Fly one of the simulator's pilots in the policy's place, recorded.

    The random pilot's stream is seeded from ``ic_seed``, so one seed names one episode.
    """
    from core.learn.demo_flight import make_pilot, pilot_caption
    from core.runner import sim_rig
    from core.runner.pilots import stand_in_policy

    rig = sim_rig(env, make_pilot(pilot, ic_seed), ic_seed=ic_seed)
    return _fly_recorded(rig, stand_in_policy(), pilot_caption, seed=0, greedy=False)


def _fly_learned(
    env: RiverEnv, net: RiverNet, overseer: str, *, ic_seed: int, greedy: bool
) -> tuple[DemoFlight, list[bool], dict[str, Any]]:
    """Fly ``net`` (under the scripted overseer if asked), recorded.

    Sampling, and the overseer's own stream, are seeded from ``ic_seed`` so that one
    seed names one episode, as for the simulator's pilots.
    """
    from core.learn.demo_flight import overseen_caption
    from core.overseer import ScriptedOverseer
    from core.runner import ScriptedDecider, Unreviewed, sim_rig

    judge = ScriptedOverseer(seed=ic_seed) if overseer == "scripted" else None
    decider = ScriptedDecider(judge, env) if judge is not None else Unreviewed()
    rig = sim_rig(env, decider, ic_seed=ic_seed)
    flight = _fly_recorded(rig, net, overseen_caption, seed=ic_seed, greedy=greedy)
    episode = flight.episode
    extra = {
        "overseer": overseer,
        "greedy": greedy,
        "interventions": episode.interventions,
        "intervention_rate": episode.intervention_rate,
    }
    return flight, flight.overrides, extra


def _fly_recorded(
    rig: Rig, net: RiverNet, caption: Caption, *, seed: int, greedy: bool
) -> DemoFlight:
    """``fly_episode`` on ``rig`` with a ``FlightRecorder`` taking every frame and pose."""
    from core.learn.demo_flight import FlightRecorder
    from core.runner import fly_episode

    assert rig.sim is not None  # a sim rig always has its simulated vehicle
    recorder = FlightRecorder(rig.sim, record_frames=True, caption=caption)
    episode = fly_episode(rig, net, observers=[recorder], greedy=greedy, seed=seed)
    return recorder.flight(episode)
