"""Relative safe corridors: per pair of drones that can meet, one halfspace of their relative motion per unit.

A unit is a run of global steps in which both drones of a pair stay in one action each (a straight constant-speed
move or a hold) and their corridors come near: there the scheduled relative motion r = p_j − p_i is one straight
segment. Scaled by the pair's envelope radii grown by the margin (c' = c + margin; inside the grown envelope ⇔
scaled norm < 1), a schedule that keeps the margin keeps that segment outside the unit ball, so the plane through
its closest point q separates it: n · r / c' ≥ min(1, |q|), n = q / |q|. All relative control points of the two
drones' sub-curves over the unit on that side keep the pair apart for the whole unit (convex hull), whatever the
step durations — and the schedule flown through any shared monotone time warp satisfies it (Park, Kim, Jang, Kim,
ICRA 2020). Unlike a plane per drone (Hönig et al. 2018) this separates followers and late crossings too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.corridor import Corridors
from compiler.grid import StepGrid
from core.bodies import separation_radii
from mapf.validate import DIST_TOL


@dataclass(frozen=True, eq=False)
class Units:
    """Relative constraints w · (x_j − x_i) ≥ rhs over steps [s0, s1) of pair (i, j), i < j; shapes (u,), w (u, 3).

    `room` is the scaled distance of the scheduled relative segment from the grown envelope (|q| − 1, ≥ 0 when the
    margin holds); `t_closest` its instant in schedule time."""

    i: np.ndarray
    j: np.ndarray
    s0: np.ndarray
    s1: np.ndarray
    w: np.ndarray
    rhs: np.ndarray
    room: np.ndarray
    t_closest: np.ndarray

    def __len__(self) -> int:
        return len(self.i)

    def refit(self, w: np.ndarray, keep: np.ndarray) -> Units:
        """The same units with the normals of rows `keep` (bool) replaced by w (u, 3) (same scaling)."""
        return Units(self.i, self.j, self.s0, self.s1, np.where(keep[:, None], w, self.w), self.rhs, self.room,
                     self.t_closest)


def pair_radii(radii: np.ndarray, i: np.ndarray, j: np.ndarray, margin: float) -> np.ndarray:
    """Envelope radii (p, 3) of pairs (i, j) grown by the margin (m): c' = c + margin on every axis."""
    return separation_radii(radii[i], radii[j]) + margin


def nearby_pairs(
    grid: StepGrid, corr: Corridors, radii: np.ndarray, margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, step), i < j, whose corridors can come within the grown envelope in that step (others cannot meet).

    Corridor points are within corr.radius of their segments, so a pair whose action segments are at scaled
    distance ≥ 1 + 2·radius / min(c') can never come closer than 1; a bounding-box test screens first."""
    n, m, _ = corr.lo.shape
    ii, jj = np.triu_indices(n, 1)
    c = pair_radii(radii, ii, jj, margin)
    reach = 1.0 + 2 * corr.radius / c.min(axis=1)
    out_i, out_j, out_s = [], [], []
    for s in range(m):
        lo, hi = corr.lo[:, s], corr.hi[:, s]
        k = np.flatnonzero(np.all((lo[ii] - c < hi[jj]) & (lo[jj] - c < hi[ii]), axis=1))
        if len(k):
            a0, a1 = grid.seg0[ii[k], s] / c[k], grid.seg1[ii[k], s] / c[k]
            b0, b1 = grid.seg0[jj[k], s] / c[k], grid.seg1[jj[k], s] / c[k]
            ya, yb = closest_points(a0, a1, b0, b1)
            k = k[np.linalg.norm(yb - ya, axis=1) < reach[k]]
        out_i.append(ii[k])
        out_j.append(jj[k])
        out_s.append(np.full(len(k), s))
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_s)


def relative_units(grid: StepGrid, corr: Corridors, radii: np.ndarray, margin: float) -> tuple[Units, Units]:
    """Units of every nearby pair: those where at least one drone has pieces (is inside its window), and those
    where both hold still (nothing to constrain; kept for the margin check)."""
    radii = np.asarray(radii, dtype=float)
    pi, pj, ps = nearby_pairs(grid, corr, radii, margin)
    order = np.lexsort((ps, pj, pi))
    pi, pj, ps = pi[order], pj[order], ps[order]
    # a new unit where the pair changes, a step is skipped, or either drone changes action
    new = np.ones(len(pi), dtype=bool)
    if len(pi) > 1:
        same = (pi[1:] == pi[:-1]) & (pj[1:] == pj[:-1]) & (ps[1:] == ps[:-1] + 1)
        same &= grid.action[pi[1:], ps[1:]] == grid.action[pi[1:], ps[:-1]]
        same &= grid.action[pj[1:], ps[1:]] == grid.action[pj[1:], ps[:-1]]
        same &= grid.active[pi[1:], ps[1:]] == grid.active[pi[1:], ps[:-1]]
        same &= grid.active[pj[1:], ps[1:]] == grid.active[pj[1:], ps[:-1]]
        new[1:] = ~same
    first = np.flatnonzero(new)
    last = np.concatenate([first[1:], [len(pi)]])[: len(first)].astype(np.int64) - 1
    i, j, s0, s1 = pi[first], pj[first], ps[first], ps[last] + 1
    c = pair_radii(radii, i, j, margin)
    r0 = (grid.p0[j, s0] - grid.p0[i, s0]) / c
    r1 = (grid.p1[j, s1 - 1] - grid.p1[i, s1 - 1]) / c
    q, f = closest_to_origin(r0, r1)
    dist = np.linalg.norm(q, axis=1)
    nrm = q / np.maximum(dist, 1e-12)[:, None]
    t_closest = grid.times[s0] + f * (grid.times[s1] - grid.times[s0])
    units = Units(i, j, s0, s1, nrm / c, np.minimum(dist, 1.0), dist - 1.0, t_closest)
    both_hold = ~(grid.active[i, s0] | grid.active[j, s0])
    return _select(units, ~both_hold), _select(units, both_hold)


def _select(u: Units, keep: np.ndarray) -> Units:
    return Units(*(getattr(u, f)[keep] for f in ("i", "j", "s0", "s1", "w", "rhs", "room", "t_closest")))


def too_close(units: Units, radii: np.ndarray, margin: float) -> np.ndarray:
    """Indices of units whose scheduled relative motion enters the grown envelope beyond the validator's slack."""
    c = pair_radii(np.asarray(radii, dtype=float), units.i, units.j, margin)
    return np.flatnonzero(units.room < -DIST_TOL / c.min(axis=1))


def margin_metres(r: np.ndarray, c: np.ndarray, iters: int = 40) -> np.ndarray:
    """Largest m (…,) with r (…, 3) outside the envelope c (…, 3) grown by m on every axis (negative: inside).

    ‖r / (c + m)‖ falls as m grows, so bisection on [−min(c), ‖r‖] finds where it is 1."""
    lo = -c.min(axis=-1) * (1 - 1e-9)
    hi = np.linalg.norm(r, axis=-1)
    for _ in range(iters):
        mid = (lo + hi) / 2
        outside = np.linalg.norm(r / (c + mid[..., None]), axis=-1) >= 1.0
        lo, hi = np.where(outside, mid, lo), np.where(outside, hi, mid)
    return lo


def closest_to_origin(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points (…, 3) of segments [a, b] to the origin and their fractions along the segments."""
    d = b - a
    dd = np.einsum("...k,...k->...", d, d)
    f = np.clip(np.divide(-np.einsum("...k,...k->...", a, d), dd, out=np.zeros_like(dd), where=dd > 1e-18), 0, 1)
    return a + f[..., None] * d, f


def closest_points(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of segments [a0, a1] and [b0, b1] (…, 3), vectorised (Ericson, Real-Time Collision Detection)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    aa = np.einsum("...k,...k->...", d1, d1)
    ee = np.einsum("...k,...k->...", d2, d2)
    ff = np.einsum("...k,...k->...", d2, r)
    cc = np.einsum("...k,...k->...", d1, r)
    bb = np.einsum("...k,...k->...", d1, d2)
    eps = 1e-12
    denom = aa * ee - bb * bb
    s = np.where(denom > eps, np.clip((bb * ff - cc * ee) / np.where(denom > eps, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(aa <= eps, 0.0, s)
    t = np.where(ee > eps, (bb * s + ff) / np.where(ee > eps, ee, 1.0), 0.0)
    # t outside [0, 1]: clamp it and recompute s for that t
    t_lo, t_hi = t < 0.0, t > 1.0
    t = np.clip(t, 0.0, 1.0)
    s_lo = np.where(aa > eps, np.clip(-cc / np.where(aa > eps, aa, 1.0), 0.0, 1.0), 0.0)
    s_hi = np.where(aa > eps, np.clip((bb - cc) / np.where(aa > eps, aa, 1.0), 0.0, 1.0), 0.0)
    s = np.where(t_lo | (ee <= eps), s_lo, np.where(t_hi, s_hi, s))
    return a0 + s[..., None] * d1, b0 + t[..., None] * d2
