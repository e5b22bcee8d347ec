"""Separating planes between drones, per step and per nearby pair, from the schedule alone.

In the coordinates scaled by the pair's separation radii c (collision ⇔ scaled distance < 1) the two drones'
scheduled sub-segments over a (sub-)interval of a step are separated by the perpendicular bisector of their
closest points — the hard-margin SVM of two segments. Each drone keeps the control points of its sub-curve over
that interval on its own side, half the gap away from the plane, so any two solutions stay ≥ gap apart at every
instant of it. Planes depend only on the schedule (and on the step's fraction, not its duration), so the drones'
QPs are independent and any shared time warp keeps them valid. When two drones follow each other closely the
whole step's segments overlap; the step is then split into 2, 4, 8 or 16 sub-intervals (exact de Casteljau
sub-curves), and pinned to the seed when even that does not separate them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler import bezier
from compiler.corridor import Corridors
from compiler.grid import StepGrid
from mapf.validate import separation_radii

#: Sub-interval counts tried per step, coarse to fine.
LEVELS = (1, 2, 4, 8, 16)


@dataclass(frozen=True, eq=False)
class Planes:
    """Rows w · x ≤ rhs for every control point of drone `drone`'s sub-curve over [u0, u1] of step `step`.

    `other` is the drone kept away from; the pair keeps a scaled gap of 1 between the planes' two offsets;
    `slack` is how far (scaled) the seeds' sub-segments are apart beyond that: room to deviate from the seed."""

    drone: np.ndarray
    other: np.ndarray
    step: np.ndarray
    u0: np.ndarray
    u1: np.ndarray
    w: np.ndarray  # (r, 3)
    rhs: np.ndarray
    slack: np.ndarray


def nearby_pairs(grid: StepGrid, corr: Corridors, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, step), i < j, whose corridors can come within separation distance in that step (others cannot meet).

    Corridor points are within corr.radius of their segments, so a pair whose action segments are at scaled
    distance ≥ 1 + 2·radius / min(c) can never be closer than 1; a bounding-box test screens first."""
    n, m, _ = corr.lo.shape
    ii, jj = np.triu_indices(n, 1)
    c = separation_radii(radii[ii], radii[jj])  # (p, 3)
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


def separating_planes(grid: StepGrid, corr: Corridors, radii: np.ndarray) -> tuple[Planes, np.ndarray]:
    """Planes for every nearby pair and step (rows only for drones active then), and the pinned steps (n, m).

    Planes separate the two drones' seed sub-curves over each sub-interval: the seed flies each step of the
    schedule rest-to-rest (`SEED`), so its sub-curve over [u0, u1] lies on the scheduled segment between the
    fractions spanned by its control points, and the seed satisfies every plane by construction. A pair whose
    sub-segments stay closer than 1 even at the finest level (drones following at touching distance) is pinned
    in that step: both fly exactly the seed there, which keeps the schedule's own separation."""
    radii = np.asarray(radii, dtype=float)
    pi, pj, ps = nearby_pairs(grid, corr, radii)
    need = grid.active[pi, ps] | grid.active[pj, ps]
    pi, pj, ps = pi[need], pj[need], ps[need]
    c = separation_radii(radii[pi], radii[pj])
    todo = np.ones(len(pi), dtype=bool)
    rows: list[tuple[np.ndarray, ...]] = []
    for level in LEVELS:
        idx = np.flatnonzero(todo)
        if len(idx) == 0:
            break
        f0, f1 = seed_fractions(level)
        u0 = np.broadcast_to(np.arange(level) / level, (len(idx), level))
        u1 = np.broadcast_to(np.arange(1, level + 1) / level, (len(idx), level))
        # the swept sub-segment covers both the rest-to-rest seed and the schedule's own constant-speed timing
        f0, f1 = np.minimum(f0, u0[0]), np.maximum(f1, u1[0])
        a0, a1, b0, b1 = (_at(grid, who[idx], ps[idx], f) for who in (pi, pj) for f in (f0, f1))
        cc = c[idx][:, None, :]
        ya, yb = closest_points(a0 / cc, a1 / cc, b0 / cc, b1 / cc)
        dist = np.linalg.norm(yb - ya, axis=2)  # (p, level)
        done = np.all(dist >= 1.0, axis=1)
        sel = idx[done]
        if len(sel):
            d = dist[done]
            nrm = (yb - ya)[done] / d[..., None]
            mid = np.einsum("pkx,pkx->pk", nrm, (ya + yb)[done]) / 2
            rows.append((sel, u0[done], u1[done], nrm / cc[done], mid, d))
        todo[sel] = False
    pinned = np.zeros(grid.active.shape, dtype=bool)
    left = np.flatnonzero(todo)
    pinned[pi[left], ps[left]] = True
    pinned[pj[left], ps[left]] = True
    pinned &= grid.active
    return _assemble(rows, pi, pj, ps, grid.active), pinned


#: The seed's profile in every step: rest-to-rest degree 7 (35u⁴ − 84u⁵ + 70u⁶ − 20u⁷), zero velocity,
#: acceleration and jerk at both ends — so the seed is C³ at every joint and feasible for any step durations.
SEED = np.array([0, 0, 0, 0, 1, 1, 1, 1], dtype=float)


def seed_fractions(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Per sub-interval k of `level`, the range [f0, f1] of segment fractions the seed's control points span."""
    f = np.array([bezier.split_matrix(k / level, (k + 1) / level) @ SEED for k in range(level)])
    return f.min(axis=1), f.max(axis=1)


def _at(grid: StepGrid, who: np.ndarray, step: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """Scheduled positions (p, level, 3) of drones `who` at segment fractions frac (level,) of steps `step`."""
    p0 = grid.p0[who, step][:, None, :]
    p1 = grid.p1[who, step][:, None, :]
    return p0 + frac[None, :, None] * (p1 - p0)


def _assemble(rows: list, pi: np.ndarray, pj: np.ndarray, ps: np.ndarray, active: np.ndarray) -> Planes:
    fields: dict[str, list[np.ndarray]] = {k: [] for k in ("drone", "other", "step", "u0", "u1", "w", "rhs", "slack")}
    for sel, u0, u1, w, mid, dist in rows:
        level = u0.shape[1]
        for side, (me, you) in enumerate(((pi, pj), (pj, pi))):
            keep = np.repeat(active[me[sel], ps[sel]], level)
            sign = 1.0 if side == 0 else -1.0
            # side 0 (i): n·y ≤ mid - gap/2;  side 1 (j): n·y ≥ mid + gap/2  ⇔  -n·y ≤ -(mid + gap/2)
            fields["drone"].append(np.repeat(me[sel], level)[keep])
            fields["other"].append(np.repeat(you[sel], level)[keep])
            fields["step"].append(np.repeat(ps[sel], level)[keep])
            fields["u0"].append(u0.reshape(-1)[keep])
            fields["u1"].append(u1.reshape(-1)[keep])
            fields["w"].append((sign * w).reshape(-1, 3)[keep])
            fields["rhs"].append((sign * mid - 0.5).reshape(-1)[keep])
            fields["slack"].append((dist - 1.0).reshape(-1)[keep])
    if not fields["drone"]:
        z = np.zeros(0)
        return Planes(z.astype(np.int64), z.astype(np.int64), z.astype(np.int64), z, z, np.zeros((0, 3)), z, z)
    cat = {k: np.concatenate(v) for k, v in fields.items()}
    return Planes(**cat)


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


def reseparate(planes: Planes, ctrl: np.ndarray, radii: np.ndarray) -> Planes:
    """Planes re-fitted to the smoothed sub-curves (control points ctrl (n, m, 3, 8)), where that keeps the gap.

    Per row the plane is rebuilt from the pair's two sub-curve control polygons (scaled): normal along their
    centroids' difference, offset halfway between the polygons' projections. Both drones of a pair compute it
    from the same data, so they agree; where the polygons are not 1 apart that way, the row is kept."""
    if len(planes.drone) == 0:
        return planes
    split = bezier.split_matrices(planes.u0, planes.u1)
    lo = np.minimum(planes.drone, planes.other)
    hi = np.maximum(planes.drone, planes.other)
    c = separation_radii(radii[lo], radii[hi])[:, None, :]
    qa = np.einsum("rjl,ral->rja", split, ctrl[lo, planes.step]) / c  # (r, 8, 3) scaled
    qb = np.einsum("rjl,ral->rja", split, ctrl[hi, planes.step]) / c
    d = qb.mean(axis=1) - qa.mean(axis=1)
    nrm = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    top_a = np.einsum("rja,ra->rj", qa, nrm).max(axis=1)
    low_b = np.einsum("rja,ra->rj", qb, nrm).min(axis=1)
    ok = low_b - top_a >= 1.0
    mid = (top_a + low_b) / 2
    mine = planes.drone == lo
    w_new = np.where(mine[:, None], nrm, -nrm) / c[:, 0, :]
    rhs_new = np.where(mine, mid, -mid) - 0.5
    return Planes(
        planes.drone, planes.other, planes.step, planes.u0, planes.u1,
        np.where(ok[:, None], w_new, planes.w), np.where(ok, rhs_new, planes.rhs), planes.slack,
    )
