"""A sortie's flown trajectory, coloured as in the paper's field figure.

Executed agent steps are green dots, overrides red, the trajectory's end orange (its
dot, and a sphere at ``.../trajectory/end`` that stays visible under the drone); a line
joins consecutive positions in the colour of the step that flew it. Points live in
chunks of ``CHUNK_POINTS`` nodes (``.../trajectory/{k}/dots`` and ``.../lines``) so an
update resends at most one chunk however long the sortie runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import viser

# The paper's colours (matplotlib's tab:green, tab:red, tab:orange), as in episode_media.
AGENT_RGB = (44, 160, 44)
OVERRIDE_RGB = (214, 39, 40)
END_RGB = (255, 127, 14)
CHUNK_POINTS = 32  # small: a step resends its chunk (~1 KB at most)
DOT_SIZE_M = 0.6
END_MARKER_M = 1.6  # radius of the sphere marking the end: seen even under the drone
LINE_PX = 3.0  # lines keep their pixel width at any distance


def step_rgb(intervened: bool, done: bool) -> tuple[int, int, int]:
    """Colour of a trajectory point: the end orange, else override red or agent green."""
    if done:
        return END_RGB
    return OVERRIDE_RGB if intervened else AGENT_RGB


@dataclass
class _Chunk:
    dots: viser.PointCloudHandle
    lines: viser.LineSegmentsHandle
    points: list[tuple[float, float, float]] = field(default_factory=list)
    colors: list[tuple[int, int, int]] = field(default_factory=list)
    segments: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = field(
        default_factory=list
    )


class TrajectoryTrack:
    """The dots and lines of one sortie under ``{root}/trajectory``; not thread-safe itself
    (``MapServer`` holds its lock around every call)."""

    def __init__(self, scene: viser.SceneApi, root: str) -> None:
        self._scene = scene
        self._root = f"{root}/trajectory"
        self._chunks: list[_Chunk] = []
        self._last: tuple[float, float, float] | None = None
        self.n_points = 0
        self.ended = False

    @property
    def chunk_names(self) -> list[str]:
        """Scene paths of the chunks drawn so far."""
        return [f"{self._root}/{k}" for k in range(len(self._chunks))]

    def start_at(self, xyz: tuple[float, float, float]) -> None:
        """Where the first step's line begins (the drone's start), if no step is drawn yet."""
        if self._last is None:
            self._last = xyz

    def add(self, xyz: tuple[float, float, float], intervened: bool, done: bool) -> None:
        """Append the position reached by a step, coloured by who chose it (or the end)."""
        rgb = step_rgb(intervened, done)
        chunk = self._chunks[-1] if self._chunks else None
        if chunk is None or len(chunk.points) >= CHUNK_POINTS:
            chunk = self._new_chunk(xyz, rgb)
        else:
            chunk.points.append(xyz)
            chunk.colors.append(rgb)
        if self._last is not None:
            chunk.segments.append((self._last, xyz))
        self._last = xyz
        self.n_points += 1
        # Fresh arrays each time: viser may keep (and later mutate) what it is given.
        chunk.dots.points = np.asarray(chunk.points, dtype=np.float32)
        chunk.dots.colors = np.asarray(chunk.colors, dtype=np.uint8)
        if chunk.segments:
            seg_rgb = np.repeat(np.asarray(chunk.colors[-len(chunk.segments) :]), 2, axis=0)
            chunk.lines.points = np.asarray(chunk.segments, dtype=np.float32)
            chunk.lines.colors = seg_rgb.reshape(-1, 2, 3).astype(np.uint8)
        if done:
            self._end_at(xyz)

    def mark_end(self) -> None:
        """Colour the last point orange (a sortie stopped without a final step saying so)."""
        if self.ended or not self._chunks:
            self.ended = True
            return
        chunk = self._chunks[-1]
        chunk.colors[-1] = END_RGB
        chunk.dots.colors = np.asarray(chunk.colors, dtype=np.uint8)
        self._end_at(chunk.points[-1])

    def _end_at(self, xyz: tuple[float, float, float]) -> None:
        if self.ended:
            return
        self.ended = True
        self._scene.add_icosphere(
            f"{self._root}/end", radius=END_MARKER_M, color=END_RGB, position=xyz, subdivisions=2
        )

    def _new_chunk(self, xyz: tuple[float, float, float], rgb: tuple[int, int, int]) -> _Chunk:
        name = f"{self._root}/{len(self._chunks)}"
        pts = np.asarray([xyz], dtype=np.float32)
        dots = self._scene.add_point_cloud(
            f"{name}/dots",
            pts,
            np.asarray([rgb], dtype=np.uint8),
            point_size=DOT_SIZE_M,
            point_shape="circle",
            precision="float32",
            point_shading="flat",
        )
        # The node needs a segment to exist: a zero-length one draws nothing until the
        # next step's segment replaces it.
        placeholder = np.repeat(pts[:, None, :], 2, axis=1)
        lines = self._scene.add_line_segments(
            f"{name}/lines",
            placeholder,
            np.asarray(rgb, dtype=np.uint8),
            thickness=LINE_PX,
            thickness_units="screen",
        )
        chunk = _Chunk(dots, lines, [xyz], [rgb])
        self._chunks.append(chunk)
        return chunk

    def colors_of(self, k: int) -> np.ndarray:
        """(n, 3) uint8 colours of chunk ``k``'s dots, as sent to viser."""
        return np.asarray(self._chunks[k].dots.colors)
