"""Obstacle-free convex corridors, one per drone and step, around the scheduled straight segment.

A corridor is a segment-aligned box whose every point lies within `margin` (in tube mode: the tube radius) of the
segment ∩ the arena shrunk by the obstacle radius ∩ one halfspace per obstacle box that reaches near (the box's
supporting plane at its point nearest to the segment, moved out by the obstacle radius: exact at edges and
corners, where a box inflated on every axis would reach beyond the rounded envelope the schedule keeps). Being
near its segment also tells which drones can meet at all (relative.nearby_pairs). All 8 control points of a piece
inside its corridor keep the whole piece inside (convex hull property).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.grid import StepGrid
from core.model import Scene

#: How far (m) a piece may leave its segment's bounding box when obstacles allow.
MARGIN = 0.15
#: Extra clearance (m) asked of obstacle halfspaces when the segment has room for it.
OBSTACLE_SLACK = 5e-3


@dataclass(frozen=True, eq=False)
class Corridors:
    """Per drone and step a box lo, hi (n, m, 3); halfspaces nrm · x ≥ off for all control points of a piece."""

    lo: np.ndarray
    hi: np.ndarray
    hs_drone: np.ndarray  # (h,) int
    hs_step: np.ndarray  # (h,) int
    hs_normal: np.ndarray  # (h, 3)
    hs_offset: np.ndarray  # (h,)
    radius: float  # every point of a corridor is within this distance (m) of its segment


def corridors(
    grid: StepGrid, obstacle_radius: np.ndarray, scene: Scene | None, tube: float | None, margin: float = MARGIN
) -> Corridors:
    """Corridors of every drone in every step (vectorised over drones, steps and obstacles)."""
    a, b = grid.seg0, grid.seg1  # (n, m, 3)
    seg_lo, seg_hi = np.minimum(a, b), np.maximum(a, b)
    grow = margin if tube is None else min(margin, tube)
    lo, hi = seg_lo - grow, seg_hi + grow
    r = np.asarray(obstacle_radius, dtype=float)[:, None, None]
    if scene is not None:
        # Inside the shrunk arena, but never so tight that the scheduled segment itself is cut (verify reports it).
        lo = np.minimum(np.maximum(lo, scene.arena.lo + r), seg_lo)
        hi = np.maximum(np.minimum(hi, scene.arena.hi - r), seg_hi)
    parts = [_obstacle_halfspaces(a, b, lo, hi, r[:, 0, 0], scene)] if scene is not None and scene.obstacles else []
    parts.append(_tube_halfspaces(a, b, grow))
    hd, hs, hn, ho = (np.concatenate(x) for x in zip(*parts, strict=True))
    return Corridors(lo, hi, hd, hs, hn, ho, grow)


def _obstacle_halfspaces(
    a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: np.ndarray, scene: Scene
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    olo = scene.obstacle_lo[None, None] - r[:, None, None, None]  # (n, 1, k, 3)
    ohi = scene.obstacle_hi[None, None] + r[:, None, None, None]
    reach = np.all((olo < hi[:, :, None]) & (ohi > lo[:, :, None]), axis=3)  # (n, m, k)
    di, ds, dk = np.nonzero(reach)
    if len(di) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
    blo, bhi = scene.obstacle_lo[dk], scene.obstacle_hi[dk]
    p, q = segment_box_closest(a[di, ds], b[di, ds], blo, bhi)
    d = p - q
    dist = np.linalg.norm(d, axis=1)
    # The box lies behind the plane through its point q nearest to the segment, so points r beyond that plane keep
    # r from the whole box; the segment is on that side (its nearest point p is, and it runs parallel to the plane
    # or away from it). Touching segments keep a face normal (the verifier names the drone and step that fails).
    face = _outward_face(p, blo, bhi)
    nrm = np.where(dist[:, None] > 1e-9, d / np.maximum(dist, 1e-12)[:, None], face)
    room = np.maximum(dist - r[di], 0.0)
    off = np.einsum("hk,hk->h", nrm, q) + r[di] + np.minimum(OBSTACLE_SLACK, room / 2)
    # Never cut the segment itself: the offset stays at or below both ends' projections.
    off = np.minimum(off, np.minimum(np.einsum("hk,hk->h", nrm, a[di, ds]), np.einsum("hk,hk->h", nrm, b[di, ds])))
    return di, ds, nrm, off


def _outward_face(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Unit normal of the box face nearest to each point (for points on or inside the box)."""
    gaps = np.concatenate([p - lo, hi - p], axis=1)  # distance to the 6 faces
    k = np.argmin(gaps, axis=1)
    out = np.zeros_like(p)
    out[np.arange(len(p)), k % 3] = np.where(k < 3, -1.0, 1.0)
    return out


def segment_box_closest(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points (p on segment [a, b], q in box [lo, hi]) for many pairs (…, 3): golden-section search.

    The distance from a point moving along a segment to a convex box is convex in the segment parameter."""
    ratio = (np.sqrt(5) - 1) / 2
    s0 = np.zeros(a.shape[:-1])
    s1 = np.ones(a.shape[:-1])

    def dist2(s: np.ndarray) -> np.ndarray:
        p = a + s[..., None] * (b - a)
        return np.sum((p - np.clip(p, lo, hi)) ** 2, axis=-1)

    for _ in range(48):
        x1 = s1 - ratio * (s1 - s0)
        x2 = s0 + ratio * (s1 - s0)
        left = dist2(x1) <= dist2(x2)
        s1 = np.where(left, x2, s1)
        s0 = np.where(left, s0, x1)
    s = (s0 + s1) / 2
    p = a + s[..., None] * (b - a)
    return p, np.clip(p, lo, hi)


def _tube_halfspaces(
    a: np.ndarray, b: np.ndarray, tube: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Six halfspaces per drone-step: a box aligned with the segment, half-width h = tube/√3 around it.

    Every point of that box is within √3·h = tube of the segment (the worst point is a corner beyond an end)."""
    n, m, _ = a.shape
    h = tube / np.sqrt(3.0)
    d = b - a
    length = np.linalg.norm(d, axis=2)
    e1 = np.where(length[..., None] > 1e-12, d / np.maximum(length, 1e-12)[..., None], np.array([1.0, 0.0, 0.0]))
    helper = np.where(np.abs(e1[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    e2 = np.cross(e1, helper)
    e2 /= np.linalg.norm(e2, axis=2, keepdims=True)
    e3 = np.cross(e1, e2)
    centre = (a + b) / 2
    half = np.stack([length / 2 + h, np.full_like(length, h), np.full_like(length, h)], axis=2)  # (n, m, 3)
    normals, offsets = [], []
    for k, e in enumerate((e1, e2, e3)):
        c = np.einsum("nmj,nmj->nm", e, centre)
        normals += [e, -e]  # e·x ≥ c - half and -e·x ≥ -(c + half)
        offsets += [c - half[..., k], -(c + half[..., k])]
    nrm = np.stack(normals, axis=2).reshape(-1, 3)
    off = np.stack(offsets, axis=2).reshape(-1)
    di, ds = np.divmod(np.arange(n * m), m)
    return np.repeat(di, 6), np.repeat(ds, 6), nrm, off


def segment_clearance(grid: StepGrid, scene: Scene) -> np.ndarray:
    """(n, m) distance (m) from each drone's scheduled motion in each step to the nearest box or arena wall.

    The arena is convex, so its walls are nearest at a segment's ends; boxes are measured exactly (convex) where
    their bounding boxes come within reach."""
    a, b = grid.p0, grid.p1
    out = np.minimum(scene.clearance(a), scene.clearance(b))
    if not scene.obstacles:
        return out
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    reach = out[..., None] + 1e-9
    gap = np.maximum(np.maximum(scene.obstacle_lo - hi[..., None, :], lo[..., None, :] - scene.obstacle_hi), 0.0)
    near = np.linalg.norm(gap, axis=-1) < reach  # (n, m, k): the box may be nearer than the walls
    di, ds, dk = np.nonzero(near)
    if len(di):
        p, q = segment_box_closest(a[di, ds], b[di, ds], scene.obstacle_lo[dk], scene.obstacle_hi[dk])
        np.minimum.at(out, (di, ds), np.linalg.norm(p - q, axis=1))
    return out
