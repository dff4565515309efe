"""Pictures of a simulated episode: FPV frames with the mask overlay, video, top-down map."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from core.perception.patchify import GRID
from core.sim.river import River

if TYPE_CHECKING:
    from matplotlib.axes import Axes

WATER_TINT_RGB = np.array([0, 220, 255], dtype=np.float32)
INSET_PX = 128  # side of the patch-grid inset drawn in the frame's corner
CAPTION_RGB = (255, 255, 255)
# The paper's HITL trajectory colours (Fig. online trajectories).
AGENT_STEP_COLOR = "tab:green"
OVERRIDE_STEP_COLOR = "tab:red"
END_COLOR = "tab:orange"


def fpv_overlay(
    rgb: np.ndarray,
    mask: np.ndarray,
    obs: np.ndarray,
    caption: str = "",
    caption_rgb: tuple[int, int, int] = CAPTION_RGB,
) -> np.ndarray:
    """The display frame with the water mask tinted, the 16x16 patch grid inset and a caption.

    ``mask`` is the (128, 128) mask the policy saw, ``obs`` its (256,) patch bits;
    ``caption_rgb`` colours the caption (e.g. red for an overseer's override).
    """
    h, w = rgb.shape[:2]
    water = (np.asarray(mask) >= 0.5).astype(np.uint8)
    big = cv2.resize(water, (w, h), interpolation=cv2.INTER_NEAREST)
    tint = np.empty_like(rgb)
    tint[:] = WATER_TINT_RGB.astype(np.uint8)
    tinted = cv2.addWeighted(rgb, 0.65, tint, 0.35, 0.0)
    frame = rgb.copy()
    cv2.copyTo(tinted, big, frame)
    edges = cv2.morphologyEx(big, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    cv2.copyTo(np.full_like(rgb, 255), edges, frame)

    grid = np.asarray(obs).reshape(GRID, GRID).astype(np.uint8) * 255
    inset = cv2.resize(grid, (INSET_PX, INSET_PX), interpolation=cv2.INTER_NEAREST)
    inset_rgb = np.stack([inset // 4, inset // 2 + 40, inset], axis=-1).astype(np.uint8)
    side = min(INSET_PX, h - 8, w - 8)
    if side > 16:
        frame[4 : 4 + side, 4 : 4 + side] = inset_rgb[:side, :side]
        cv2.rectangle(frame, (3, 3), (4 + side, 4 + side), (255, 255, 255), 1)
    if caption and h > 40:
        # A darkened strip keeps the caption readable over bright water or sky.
        strip = frame[h - 26 :]
        strip[:] = cv2.convertScaleAbs(strip, alpha=0.4)
        # A long caption shrinks to fit rather than running off the frame's edge.
        (text_w, _), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        scale = 0.5 * min(1.0, (w - 16) / max(text_w, 1))
        cv2.putText(
            frame,
            caption,
            (8, h - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            caption_rgb,
            1,
            cv2.LINE_AA,
        )
    return frame


def write_mp4(frames: Sequence[np.ndarray], path: Path, fps: int = 10) -> Path:
    """Encode RGB frames as an H.264 MP4 with imageio-ffmpeg."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(
        str(path),
        fps=fps,
        codec="libx264",
        quality=7,
        macro_block_size=8,
        ffmpeg_log_level="error",
        ffmpeg_params=["-preset", "veryfast"],  # the demo video need not be tiny
    )
    # Entered as a name, not through ``as``: imageio's stubs type ``__enter__`` as the
    # base class, which has no ``append_data``.
    with writer:
        for frame in frames:
            writer.append_data(frame)
    return path


def write_png_strip(
    frames: Sequence[np.ndarray], path: Path, max_tiles: int = 12, tile_width: int = 320
) -> Path:
    """A grid of evenly spaced frames as one PNG (the no-ffmpeg fallback)."""
    if not frames:
        raise ValueError("no frames to write")
    idx = np.unique(
        np.linspace(0, len(frames) - 1, min(max_tiles, len(frames))).round().astype(int)
    )
    h, w = frames[0].shape[:2]
    tile_h = round(h * tile_width / w)
    tiles = [cv2.resize(frames[i], (tile_width, tile_h), interpolation=cv2.INTER_AREA) for i in idx]
    per_row = min(4, len(tiles))
    while len(tiles) % per_row:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + per_row]) for i in range(0, len(tiles), per_row)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    return path


def write_topdown(
    river: River,
    trajectory: np.ndarray | Sequence[tuple[float, float]],
    path: Path,
    title: str = "",
    margin_m: float = 40.0,
    overrides: Sequence[bool] | None = None,
) -> Path:
    """A top-down PNG of the river (water, banks, bridges) with the flown trajectory.

    With ``overrides`` (one flag per step, so one fewer than trajectory points), each
    step's end point is dotted green (the agent's action flew) or red (an override),
    and the end orange, as in the paper's HITL trajectory figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = river.raster
    rows, cols = r.shape
    extent = (
        r.origin[0],
        r.origin[0] + cols * r.cell_m,
        r.origin[1],
        r.origin[1] + rows * r.cell_m,
    )
    pts = np.concatenate([river.centerline, *[t.centerline for t in river.tributaries]])
    lo = pts.min(axis=0) - margin_m
    hi = pts.max(axis=0) + margin_m
    # Size the figure to the river's extent so long, thin rivers are not lost in white.
    span_x, span_y = hi - lo
    width_in = 9.0
    height_in = float(np.clip(width_in * span_y / span_x, 3.0, 11.0)) + 0.8
    fig, ax = plt.subplots(figsize=(width_in, height_in), dpi=110)
    ax.imshow(r.color, origin="lower", extent=extent, interpolation="bilinear")
    ax.plot(river.centerline[:, 0], river.centerline[:, 1], "--", color="white", lw=0.6, alpha=0.6)
    for bridge in river.bridges:
        fp = bridge.corners_xy()
        ax.fill(fp[:, 0], fp[:, 1], color="0.75", ec="black", lw=0.8)
    for k in range(0, river.n_segments, 10):
        x, y = river.point_at(k * river.segment_length_m)
        ax.annotate(str(k), (x, y), color="white", fontsize=6, ha="center")
    traj = np.asarray(trajectory, dtype=np.float64)
    if len(traj) and overrides is not None:
        _plot_hitl_track(ax, traj, overrides)
    elif len(traj):
        ax.plot(traj[:, 0], traj[:, 1], "-", color="red", lw=1.6, label="trajectory")
        ax.plot(traj[0, 0], traj[0, 1], "o", color="yellow", ms=7, mec="black", label="start")
        ax.plot(traj[-1, 0], traj[-1, 1], "X", color="red", ms=8, mec="black", label="end")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_hitl_track(ax: Axes, traj: np.ndarray, overrides: Sequence[bool]) -> None:
    over = np.asarray(overrides, dtype=bool)
    if over.shape != (len(traj) - 1,):
        raise ValueError(f"need one override flag per step: {len(traj) - 1}, got {over.shape}")
    ends = traj[1:]  # step t's dot sits where its executed action took the drone
    n_over = int(over.sum())
    ax.plot(traj[:, 0], traj[:, 1], "-", color="white", lw=0.8, alpha=0.8)
    ax.plot(traj[0, 0], traj[0, 1], "o", color="yellow", ms=7, mec="black", label="start")
    ax.scatter(
        ends[~over, 0],
        ends[~over, 1],
        s=10,
        color=AGENT_STEP_COLOR,
        zorder=3,
        label=f"agent action ({len(over) - n_over})",
    )
    # Overrides drawn last and larger: they are the few steps a reader looks for.
    ax.scatter(
        ends[over, 0],
        ends[over, 1],
        s=22,
        color=OVERRIDE_STEP_COLOR,
        ec="black",
        lw=0.4,
        zorder=4,
        label=f"override ({n_over})",
    )
    ax.scatter(traj[-1:, 0], traj[-1:, 1], s=70, color=END_COLOR, ec="black", zorder=5, label="end")
    ax.legend(loc="upper right", fontsize=8)
