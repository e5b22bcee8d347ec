"""Closed-form proximity of agents moving linearly in time, and how long one of them must delay to stay clear.

A motion is a segment p(t) = p0 + v·(t − t0) on [t0, t1] (a wait when v = 0; t1 may be inf for staying at a goal).
Distances are normalised by the pair's separation radii (1.0 = touching), as in `core.bodies`.
These are the primitives both planners use to turn collisions into delays (wait times, safe departure times).
"""

from __future__ import annotations

import numpy as np

#: Stand-in for an unbounded common time (a goal held forever), s.
_LONG = 1.0e9


def min_separation(
    pa: np.ndarray, va: np.ndarray, ta0: np.ndarray, ta1: np.ndarray,
    pb: np.ndarray, vb: np.ndarray, tb0: np.ndarray, tb1: np.ndarray, c: np.ndarray,
) -> np.ndarray:
    """Smallest normalised distance (…,) between motions a and b over their common time; inf when they do not overlap.

    pa, pb (…, 3) are positions at ta0, tb0; va, vb (…, 3) velocities; c (…, 3) the pair's separation radii."""
    ts = np.maximum(ta0, tb0)
    span = np.minimum(np.minimum(ta1, tb1) - ts, _LONG)
    d0 = (pb + vb * (ts - tb0)[..., None] - pa - va * (ts - ta0)[..., None]) / c
    _, dmin, *_ = closest_approach(d0, (vb - va) / c, np.maximum(span, 0.0))
    return np.where(span > 0, dmin, np.inf)


def closest_approach(
    d0: np.ndarray, w: np.ndarray, span: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest point of the relative motion d0 + w·τ (…, 3), τ in [0, span]: (τ, distance, w·w, d0·w, d0·d0).

    The distance is a quadratic's square root in τ, so the minimum is the clipped vertex; the three dot products
    are returned for callers that also need the interval where the distance is below a limit. Where the quadratic
    cancels (near zero: 1e-6 off at metres apart) the distance is the norm of the closest relative position."""
    ww = np.einsum("...i,...i->...", w, w)
    dw = np.einsum("...i,...i->...", d0, w)
    dd = np.einsum("...i,...i->...", d0, d0)
    tau = np.clip(np.divide(-dw, ww, out=np.zeros_like(dw), where=ww > 0), 0.0, span)
    d2 = np.maximum(dd + 2 * dw * tau + ww * tau**2, 0.0)
    near = d2 < 1e-6 * (1.0 + dd)
    if np.any(near):
        r = d0 + w * tau[..., None]
        d2 = np.where(near, np.einsum("...i,...i->...", r, r), d2)
    return tau, np.sqrt(d2), ww, dw, dd


def _larger_root(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per row, the larger τ with |x + y·τ| = 1 (nan where there is none)."""
    a = np.einsum("ij,ij->i", y, y)
    b = np.einsum("ij,ij->i", x, y)
    disc = b * b - a * (np.einsum("ij,ij->i", x, x) - 1.0)
    ok = (a > 0) & (disc >= 0)
    return np.where(ok, (-b + np.sqrt(np.maximum(disc, 0.0))) / np.where(a > 0, a, 1.0), np.nan)


def clear_departure(
    p0: np.ndarray, v: np.ndarray, duration: np.ndarray | float, t_from: np.ndarray | float,
    qb: np.ndarray, vb: np.ndarray, tb0: np.ndarray, tb1: np.ndarray, c: np.ndarray,
) -> np.ndarray:
    """Per pair (k,), the earliest departure τ ≥ t_from at which moving p0 → p0 + v·duration avoids motion b.

    p0, v (k, 3) or (3,), duration and t_from (k,) or scalars. Returns t_from where the move already avoids b,
    inf where no delay helps (b stays forever). Clear means not closer than touching (normalised 1.0): the
    validator's slack stays free for the rounding of printed times.

    In (t, τ) the colliding set {|A + B·t + C·τ| < 1, τ ≤ t ≤ τ + D, tb0 ≤ t ≤ tb1} is convex, so the colliding
    departures form an interval; its upper end is where the set's boundary is highest in τ: on the ellipse and
    one of the four lines, on the ellipse where it is tangent to the t direction, or at a corner of the lines.
    Closed form, no search."""
    k = len(tb0)
    pa = np.broadcast_to(np.asarray(p0, dtype=float), (k, 3))
    va = np.broadcast_to(np.asarray(v, dtype=float), (k, 3))
    dur = np.broadcast_to(np.asarray(duration, dtype=float), (k,))
    start = np.broadcast_to(np.asarray(t_from, dtype=float), (k,)).copy()
    out = start.copy()
    hit = min_separation(pa, va, start, start + dur, qb, vb, tb0, tb1, c) < 1.0
    finite = np.isfinite(tb1)
    out[hit & ~finite] = np.inf
    idx = np.flatnonzero(hit & finite)
    if not idx.size:
        return out
    cc = c[idx]
    s0, s1, d = tb0[idx], tb1[idx], dur[idx]
    big_a = (qb[idx] - vb[idx] * s0[:, None] - pa[idx]) / cc
    big_b = (vb[idx] - va[idx]) / cc
    big_c = va[idx] / cc
    eps = 1e-9
    cands = []
    tau = _larger_root(big_a, big_b + big_c)  # touching as the move starts (t = τ)
    cands.append(np.where((tau >= s0 - eps) & (tau <= s1 + eps), tau, np.nan))
    tau = _larger_root(big_a + big_b * d[:, None], big_b + big_c)  # as the move ends (t = τ + D)
    cands.append(np.where((tau + d >= s0 - eps) & (tau + d <= s1 + eps), tau, np.nan))
    for edge in (s0, s1):  # as b's motion starts or ends
        tau = _larger_root(big_a + big_b * edge[:, None], big_c)
        cands.append(np.where((tau <= edge + eps) & (tau + d >= edge - eps), tau, np.nan))
    bb = np.einsum("ij,ij->i", big_b, big_b)
    moving = bb > 0
    safe_bb = np.where(moving, bb, 1.0)[:, None]
    proj_a = big_a - np.einsum("ij,ij->i", big_a, big_b)[:, None] * big_b / safe_bb
    proj_c = big_c - np.einsum("ij,ij->i", big_c, big_b)[:, None] * big_b / safe_bb
    tau = _larger_root(proj_a, proj_c)  # tangent: closest approach inside both motions
    t_star = -np.einsum("ij,ij->i", big_a + big_c * tau[:, None], big_b) / safe_bb[:, 0]
    inside = moving & (t_star >= np.maximum(tau, s0) - eps) & (t_star <= np.minimum(tau + d, s1) + eps)
    cands.append(np.where(inside, tau, np.nan))
    for t_c, tau_c in ((s0, s0), (s1, s1), (s0, s0 - d), (s1, s1 - d)):  # corners of the time constraints
        gap = big_a + big_b * t_c[:, None] + big_c * tau_c[:, None]
        cands.append(np.where(np.einsum("ij,ij->i", gap, gap) <= 1.0, tau_c, np.nan))
    best = np.stack(cands, axis=1)
    has = np.any(np.isfinite(best), axis=1)
    end = np.where(has, np.nanmax(np.where(np.isfinite(best), best, -np.inf), axis=1), s1)
    out[idx] = np.maximum(end, start[idx])
    return out
