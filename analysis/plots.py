"""Pictures of swarms among obstacle boxes: 3D and top views, planned and flown paths, error over time; GIFs.

Figures are built on `matplotlib.figure.Figure` (no pyplot state, Agg rendering) and written atomically.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from analysis.evaluate import FlownTrack
from core.files import atomic_path
from core.model import Box, Scene

log = logging.getLogger(__name__)

OBSTACLE_FACE = "#d9822b"
OBSTACLE_EDGE = "#8a4b0f"
ARENA_EDGE = "#9aa5b1"


@dataclass(frozen=True, eq=False)
class Track:
    """One drone as drawn: scheduled path (polyline), planned motion sampled at `t`, optional flight and error."""

    name: str
    path: np.ndarray
    t: np.ndarray
    planned: np.ndarray
    flown: FlownTrack | None = None
    error: np.ndarray | None = None  # deviation (n,) at the flight's samples inside [0, t[-1]]
    speed: np.ndarray | None = None  # planned speed (n,) at `t`, m/s (else from chords of `planned`)


@dataclass(frozen=True, eq=False)
class Mark:
    """A close approach to point out: the positions (k, 3) involved and what to say about it."""

    label: str
    points: np.ndarray
    colour: str = "red"


def drone_colours(n: int) -> list[tuple[float, float, float, float]]:
    """Distinct colours for n drones (tab10 up to 10, tab20 beyond, cycled)."""
    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def _box_faces(box: Box) -> list[np.ndarray]:
    lo, hi = box.lo, box.hi
    c = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1], lo[2] if i & 4 == 0 else hi[2]]
                  for i in range(8)])
    quads = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
    return [c[list(q)] for q in quads]


def _bounds(scene: Scene | None, tracks: Sequence[Track]) -> tuple[np.ndarray, np.ndarray]:
    """Plot limits: the arena, or the data with a margin when there is none."""
    if scene is not None:
        return scene.arena.lo, scene.arena.hi
    pts = np.vstack([tr.planned for tr in tracks] + [tr.flown.position for tr in tracks if tr.flown is not None])
    return pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3


def _draw_scene_3d(ax: Axes3D, scene: Scene | None, lo: np.ndarray, hi: np.ndarray) -> None:
    if scene is not None:
        for b in scene.obstacles:
            ax.add_collection3d(
                Poly3DCollection(_box_faces(b), facecolor=OBSTACLE_FACE, edgecolor=OBSTACLE_EDGE, alpha=0.25, lw=0.6)
            )
        for q in _box_faces(scene.arena):
            loop = np.vstack([q, q[:1]])
            ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], color=ARENA_EDGE, lw=0.6, alpha=0.6)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=28, azim=-58)


def _draw_scene_top(ax: Axes, scene: Scene | None, lo: np.ndarray, hi: np.ndarray) -> None:
    if scene is not None:
        for b in scene.obstacles:
            ax.add_patch(Rectangle(tuple(b.lo[:2]), *b.size[:2], facecolor=OBSTACLE_FACE, edgecolor=OBSTACLE_EDGE,
                                   alpha=0.35, lw=0.8))
        a = scene.arena
        ax.add_patch(Rectangle(tuple(a.lo[:2]), *a.size[:2], fill=False, edgecolor=ARENA_EDGE, lw=1.0))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.25)


def flight_figure(scene: Scene | None, tracks: Sequence[Track], title: str, marks: Sequence[Mark] = ()) -> Figure:
    """3D view, top view and (with flights) tracking error over time, else speed of the plan over time.

    With flights, each flown path is a wide pale band and the plan a thin line drawn over it, so the plan stays
    readable however the estimate wanders; `marks` ring the close approaches (and name them in the legend)."""
    fig = Figure(figsize=(16, 8.5), dpi=100, layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.25, 1), height_ratios=(1.5, 1))
    ax3: Axes3D = fig.add_subplot(grid[:, 0], projection="3d")
    top = fig.add_subplot(grid[0, 1])
    low = fig.add_subplot(grid[1, 1])
    lo, hi = _bounds(scene, tracks)
    _draw_scene_3d(ax3, scene, lo, hi)
    _draw_scene_top(top, scene, lo, hi)
    colours = drone_colours(len(tracks))
    flown_any = any(tr.flown is not None for tr in tracks)
    for tr, c in zip(tracks, colours, strict=True):
        if tr.flown is not None:  # first, underneath: the flight as a pale band
            w = (tr.flown.t >= 0) & (tr.flown.t <= tr.t[-1])
            p = tr.flown.position[w]
            ax3.plot(*p.T, color=c, lw=4.0, alpha=0.3, solid_capstyle="round")
            top.plot(p[:, 0], p[:, 1], color=c, lw=5.0, alpha=0.3, solid_capstyle="round")
        ax3.plot(*tr.path.T, color=c, lw=0.9, ls=":", alpha=0.9)
        ax3.plot(*tr.planned.T, color=c, lw=1.1, alpha=0.95)
        top.plot(tr.path[:, 0], tr.path[:, 1], color=c, lw=0.9, ls=":", alpha=0.9)
        top.plot(tr.planned[:, 0], tr.planned[:, 1], color=c, lw=1.1, alpha=0.95, zorder=4)
        for k, marker, size in ((0, "o", 30), (-1, "*", 110)):  # start and goal
            x, y, z = tr.path[k]
            ax3.scatter(x, y, z, color=c, marker=marker, s=size, edgecolor="k", lw=0.5, zorder=5)
            top.scatter(x, y, color=c, marker=marker, s=size, edgecolor="k", lw=0.5, zorder=5)
        if tr.flown is not None:
            if tr.error is not None:
                low.plot(tr.flown.t[w], tr.error, color=c, lw=0.9, alpha=0.75, label=tr.name)
        else:
            if tr.speed is not None:
                low.plot(tr.t, tr.speed, color=c, lw=1.3, label=tr.name)
            else:
                low.step(tr.t[1:], np.linalg.norm(np.diff(tr.planned, axis=0), axis=1) / np.diff(tr.t), color=c,
                         lw=1.3, label=tr.name)
    errs = [(tr.flown, tr.error) for tr in tracks if tr.flown is not None and tr.error is not None and len(tr.error)]
    if len(errs) > 1:
        t_grid = tracks[0].t
        mean = np.mean([np.interp(t_grid, f.t[(f.t >= 0) & (f.t <= t_grid[-1])], e) for f, e in errs], axis=0)
        low.plot(t_grid, mean, color="k", lw=2.2, label="mean")
    for mark in marks:
        pts = np.asarray(mark.points, dtype=float).reshape(-1, 3)
        ax3.scatter(*pts.T, s=240, facecolor="none", edgecolor=mark.colour, lw=2.0, zorder=7)
        top.scatter(pts[:, 0], pts[:, 1], s=300, facecolor="none", edgecolor=mark.colour, lw=2.0, zorder=7,
                    label=mark.label)
    if marks:
        # below the top view, outside it: inside, it would hide the drones' start or goal rows
        top.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=8, framealpha=0.85)
    low.set_xlabel("flight time (s)")
    low.set_ylabel("tracking error (m)" if flown_any else "planned speed (m/s)")
    low.set_ylim(bottom=0)
    low.grid(alpha=0.3)
    top.set_title("top view", fontsize=11)
    ax3.set_title("start ●   goal ★   schedule ⋯   plan ━ (thin, on top)   flown ▬ (pale band)" if flown_any else
                  "start ●   goal ★   schedule ⋯   trajectory ━", fontsize=10)
    ncol = 1 if len(tracks) <= 6 else 2 if len(tracks) <= 12 else 3
    low.legend(title="drone", fontsize=8, ncol=ncol, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.8)
    fig.suptitle(title, fontsize=14, weight="bold")
    return fig


def save_figure(fig: Figure, out_png: str | Path) -> Path:
    """Write the figure as PNG atomically (temp file in the same folder, then rename)."""
    out = Path(out_png)
    with atomic_path(out, ".png") as tmp:
        fig.savefig(tmp, format="png")
    log.info("wrote %s", out)
    return out


def swarm_figure(scene: Scene | None, tracks: Sequence[Track]) -> tuple[Figure, Axes3D, Axes]:
    """The animation's empty frame: 3D and top views of the scene side by side, far enough apart that the 3D
    view's z label (drawn outside its axes, where the layout does not see it) clears the top view's y label."""
    fig = Figure(figsize=(12, 6), dpi=80, layout="constrained")
    grid = fig.add_gridspec(1, 3, width_ratios=(1, 0.08, 1))  # the middle column: room for the z label
    ax3: Axes3D = fig.add_subplot(grid[0, 0], projection="3d")
    top = fig.add_subplot(grid[0, 2])
    lo, hi = _bounds(scene, tracks)
    _draw_scene_3d(ax3, scene, lo, hi)
    _draw_scene_top(top, scene, lo, hi)
    return fig, ax3, top


def animate_tracks(
    scene: Scene | None, tracks: Sequence[Track], out_gif: str | Path, title: str, fps: int = 10,
    max_frames: int = 120, tail: float = 2.0,
) -> Path:
    """A GIF of the swarm over [0, end]: 3D and top views, each drone a dot with a fading tail of `tail` s.

    Shows the flown positions when there are flights, else the planned ones; at most `max_frames` frames."""
    end = max(float(tr.t[-1]) for tr in tracks)
    frames = np.linspace(0.0, end, int(min(max_frames, max(2, end * fps))))
    def where(tr: Track, t: np.ndarray) -> np.ndarray:
        if tr.flown is not None:
            return tr.flown.at(t)
        return np.stack([np.interp(t, tr.t, tr.planned[:, a]) for a in range(3)], axis=-1)

    fig, ax3, top = swarm_figure(scene, tracks)
    colours = drone_colours(len(tracks))
    for tr, c in zip(tracks, colours, strict=True):
        ax3.plot(*tr.path.T, color=c, lw=1.0, ls="--", alpha=0.45)
        top.plot(tr.path[:, 0], tr.path[:, 1], color=c, lw=1.0, ls="--", alpha=0.45)
        ax3.scatter(*tr.path[-1], color=c, marker="*", s=90, edgecolor="k", lw=0.5)
        top.scatter(tr.path[-1, 0], tr.path[-1, 1], color=c, marker="*", s=110, edgecolor="k", lw=0.5, zorder=5)
    dots3 = [ax3.plot([], [], [], "o", color=c, ms=7, mec="k", mew=0.5)[0] for c in colours]
    tails3 = [ax3.plot([], [], [], color=c, lw=2)[0] for c in colours]
    dots = [top.plot([], [], "o", color=c, ms=8, mec="k", mew=0.5)[0] for c in colours]
    tails = [top.plot([], [], color=c, lw=2)[0] for c in colours]
    stamp = fig.suptitle("", fontsize=13)

    def draw(t: float) -> list[Artist]:
        span = np.linspace(max(0.0, t - tail), t, 20)
        for k, tr in enumerate(tracks):
            p = where(tr, span)
            tails3[k].set_data_3d(p[:, 0], p[:, 1], p[:, 2])
            dots3[k].set_data_3d(p[-1:, 0], p[-1:, 1], p[-1:, 2])
            tails[k].set_data(p[:, 0], p[:, 1])
            dots[k].set_data(p[-1:, 0], p[-1:, 1])
        stamp.set_text(f"{title}   t = {t:5.1f} s")
        return [*dots3, *tails3, *dots, *tails, stamp]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    out = Path(out_gif)
    with atomic_path(out, ".gif") as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps))
    log.info("wrote %s (%d frames)", out, len(frames))
    return out
