"""Lattice roadmaps: a 3D grid over a scene's arena, keeping only what a swept body can fly without touching anything.

A vertex is kept when a sphere of the obstacle radius around it stays clear of every obstacle box and inside the
arena; an edge when the capsule it sweeps does, i.e. distance(segment, box) >= r for every box (computed exactly,
see segment_box_distance) and both ends are at least r inside the arena walls (the arena is convex, so the whole
segment then is). A 2D lattice at one flight height is the one-layer case (`heights=[z]`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from core.errors import ModelError
from core.model import Roadmap, Scene

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Lattices estimated above this many vertices are refused before any array is made (memory, hours of planning).
MAX_VERTICES = 500_000
#: Above this many vertices the lattice is built with a warning naming its size (planning on it takes long).
WARN_VERTICES = 50_000

#: Rounding slack (m): a body exactly touching a wall or box (clearance == r up to float error) is clear.
CLEARANCE_EPS = 1e-9

#: Lattice neighbour offsets (forward half; the other half is their negatives) per connectivity.
_OFFSETS = {
    6: [(1, 0, 0), (0, 1, 0), (0, 0, 1)],
    18: [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1)],
}
_OFFSETS[26] = [*_OFFSETS[18], (1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1)]


def segment_box_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance between segments [a, b] and boxes [lo, hi] (all (…, 3), broadcast); 0 if they meet.

    The squared distance along the segment is convex and piecewise quadratic, with pieces split where a coordinate
    crosses a box face (≤ 6 breakpoints). Its minimum is at a breakpoint, an end, or a piece's stationary point:
    all of these are evaluated and the least taken."""
    a, b, lo, hi = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, b, lo, hi)))
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = np.concatenate([(lo - a) / d, (hi - a) / d], axis=-1)
    bp = np.where(np.isfinite(bp) & (bp > 0) & (bp < 1), bp, 0.0)
    ends = np.zeros((*a.shape[:-1], 2))
    ends[..., 1] = 1.0
    knots = np.sort(np.concatenate([ends, bp], axis=-1), axis=-1)
    s0, s1 = knots[..., :-1], knots[..., 1:]
    mid = (s0 + s1) / 2
    p = a[..., None, :] + mid[..., None] * d[..., None, :]
    below, above = p < lo[..., None, :], p > hi[..., None, :]
    # On a piece, the residual on an active axis is g + s h (g = a - face, h = d); inactive axes contribute 0.
    g = np.where(below, a[..., None, :] - lo[..., None, :], np.where(above, a[..., None, :] - hi[..., None, :], 0.0))
    h = np.where(below | above, d[..., None, :], 0.0)
    hh = (h * h).sum(-1)
    star = np.divide(-(g * h).sum(-1), hh, out=mid.copy(), where=hh > 0)
    cand = np.concatenate([knots, np.clip(star, s0, s1)], axis=-1)
    q = a[..., None, :] + cand[..., None] * d[..., None, :]
    gap = np.maximum(np.maximum(lo[..., None, :] - q, q - hi[..., None, :]), 0.0)
    return np.sqrt((gap * gap).sum(-1).min(-1))


def segments_clear(scene: Scene, a: np.ndarray, b: np.ndarray, radius: float, chunk: int = 4096) -> np.ndarray:
    """(m,) bool: does a sphere of `radius` swept along segment [a[k], b[k]] stay in the arena and off every box?"""
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    r = radius - CLEARANCE_EPS
    arena = scene.arena
    inside = np.ones(len(a), dtype=bool)
    for p in (a, b):
        inside &= np.minimum(p - arena.lo, arena.hi - p).min(axis=1) >= r
    if not scene.obstacles:
        return inside
    lo, hi = scene.obstacle_lo, scene.obstacle_hi
    out = inside.copy()
    for start in range(0, len(a), chunk):
        sl = slice(start, start + chunk)
        sa, sb = a[sl], b[sl]
        # Only (segment, box) pairs whose bounding boxes come within r need the exact test.
        smin, smax = np.minimum(sa, sb), np.maximum(sa, sb)
        gap = np.maximum(np.maximum(lo[None] - smax[:, None], smin[:, None] - hi[None]), 0.0)
        near = np.linalg.norm(gap, axis=-1) < r
        ks, kb = np.nonzero(near & out[sl][:, None])
        if len(ks):
            dist = segment_box_distance(sa[ks], sb[ks], lo[kb], hi[kb])
            bad = np.unique(ks[dist < r])
            out[start + bad] = False
    return out


def _axis_count(lo: float, hi: float, spacing: float, inset: float | None, radius: float) -> float:
    """How many grid lines _axis makes on one axis (a float: it may be astronomically large, even inf)."""
    span = hi - lo - 2 * radius if inset is None else hi - lo - inset
    if span < (-CLEARANCE_EPS if inset is None else 0.0):
        return 0.0
    q = max(span, 0.0) / spacing + 1e-9
    return math.floor(q) + 1.0 if math.isfinite(q) else math.inf


def _axis(lo: float, hi: float, spacing: float, inset: float | None, radius: float) -> np.ndarray:
    """Grid coordinates on one axis: from lo + inset up to hi, or (inset None) centred in [lo + r, hi - r]."""
    n = int(_axis_count(lo, hi, spacing, inset, radius))
    start = lo + (hi - lo - (n - 1) * spacing) / 2 if inset is None else lo + inset
    return start + spacing * np.arange(n)


def _check_size(counts: list[float], connectivity: int) -> None:
    """Refuse a lattice of more than MAX_VERTICES (estimated from the axis counts), warn above WARN_VERTICES."""
    vertices = math.prod(counts)
    if vertices <= WARN_VERTICES:
        return
    size = (f"about {vertices:.3g} vertices and {vertices * connectivity / 2:.3g} edges "
            f"({' x '.join(f'{c:.3g}' for c in counts)} grid lines)")
    if vertices > MAX_VERTICES:
        raise ModelError(f"lattice: {size}, more than the {MAX_VERTICES} a roadmap may have: choose a larger spacing "
                         "(or heights)")
    logger.warning("lattice: %s; building it takes seconds and planning on it may take long", size)


def lattice_roadmap(
    scene: Scene,
    spacing: float | Sequence[float] | np.ndarray,
    connectivity: int = 6,
    obstacle_radius: float = 0.0,
    inset: float | Sequence[float] | np.ndarray | None = None,
    heights: Sequence[float] | None = None,
) -> Roadmap:
    """A lattice roadmap over `scene.arena` with the given spacing (m, one or per axis) and 6/18/26-connectivity.

    Grid lines start at arena lo + `inset` (m, one or per axis) and go up to arena hi; without an inset they are
    centred in the span a body of `obstacle_radius` can reach. `heights` fixes the z layers (one layer = a 2D
    lattice at that height). Vertices are numbered with z fastest, then y, then x, coordinates rounded to 1 nm;
    only clear vertices and edges (see the module docstring) are kept. A lattice estimated above MAX_VERTICES is
    refused (ModelError naming its size) before any array is made."""
    if connectivity not in _OFFSETS:
        raise ModelError(f"lattice: connectivity must be 6, 18 or 26, got {connectivity}")
    sp = np.broadcast_to(np.asarray(spacing, dtype=float), (3,))
    if not np.all(sp > 0):
        raise ModelError(f"lattice: expected spacing > 0, got {sp.tolist()}")
    if obstacle_radius < 0:
        raise ModelError(f"lattice: expected obstacle radius >= 0, got {obstacle_radius}")
    ins = None if inset is None else np.broadcast_to(np.asarray(inset, dtype=float), (3,))
    arena = scene.arena
    counts = [_axis_count(float(arena.lo[k]), float(arena.hi[k]), float(sp[k]),
                          None if ins is None else float(ins[k]), obstacle_radius) for k in range(3)]
    if heights is not None:
        counts[2] = float(len(heights))
    _check_size(counts, connectivity)
    axes = [
        _axis(float(arena.lo[k]), float(arena.hi[k]), float(sp[k]), None if ins is None else float(ins[k]),
              obstacle_radius)
        for k in range(3)
    ]
    if heights is not None:
        axes[2] = np.asarray(heights, dtype=float).reshape(-1)
    shape = tuple(len(ax) for ax in axes)
    # Rounded to 1 nm so that float noise (0.4 + 2 * 0.6 = 1.5999999999999999) does not reach the files.
    grid = np.round(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), 9)
    clear = scene.clearance(grid) >= obstacle_radius - CLEARANCE_EPS
    idx = np.arange(len(grid)).reshape(shape)
    pairs = []
    for off in _OFFSETS[connectivity]:
        src = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape, strict=True))
        dst = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip(off, shape, strict=True))
        pairs.append(np.stack([idx[src].ravel(), idx[dst].ravel()], axis=1))
    cand = np.concatenate(pairs)
    cand = cand[clear[cand[:, 0]] & clear[cand[:, 1]]]
    ok = segments_clear(scene, grid[cand[:, 0]], grid[cand[:, 1]], obstacle_radius)
    keep = np.flatnonzero(clear)
    new_id = np.full(len(grid), -1, np.int64)
    new_id[keep] = np.arange(len(keep))
    edges = new_id[cand[ok]]
    logger.debug("lattice %s: %d of %d vertices, %d of %d edges clear", shape, len(keep), len(grid), len(edges),
                 len(cand))
    return Roadmap(grid[keep], edges)
