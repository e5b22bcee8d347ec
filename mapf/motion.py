"""Closed-form proximity of agents moving linearly in time, and how long one of them must delay to stay clear.

A motion is a segment p(t) = p0 + v·(t − t0) on [t0, t1] (a wait when v = 0; t1 may be inf for staying at a goal).
Distances are normalised by the pair's separation radii (1.0 = touching), as in `mapf.validate`.
These are the primitives both planners use to turn collisions into delays (wait times, safe departure times).
"""

from __future__ import annotations

import numpy as np

#: Stand-in for an unbounded common time (a goal held forever), s.
_LONG = 1.0e9
#: Bisection steps for the end of a conflict interval: 2⁻⁴⁸ of the bracket, far below the 1 ms of printed times.
_BISECT_STEPS = 48


def min_separation(
    pa: np.ndarray, va: np.ndarray, ta0: np.ndarray, ta1: np.ndarray,
    pb: np.ndarray, vb: np.ndarray, tb0: np.ndarray, tb1: np.ndarray, c: np.ndarray,
) -> np.ndarray:
    """Smallest normalised distance (…,) between motions a and b over their common time; inf when they do not overlap.

    pa, pb (…, 3) are positions at ta0, tb0; va, vb (…, 3) velocities; c (…, 3) the pair's separation radii."""
    ts = np.maximum(ta0, tb0)
    span = np.minimum(np.minimum(ta1, tb1) - ts, _LONG)
    d0 = (pb + vb * (ts - tb0)[..., None] - pa - va * (ts - ta0)[..., None]) / c
    w = (vb - va) / c
    ww = np.einsum("...i,...i->...", w, w)
    dw = np.einsum("...i,...i->...", d0, w)
    dd = np.einsum("...i,...i->...", d0, d0)
    tau = np.clip(np.divide(-dw, ww, out=np.zeros_like(dw), where=ww > 0), 0.0, np.maximum(span, 0.0))
    dmin = np.sqrt(np.maximum(dd + 2 * dw * tau + ww * tau**2, 0.0))
    return np.where(span > 0, dmin, np.inf)


def clear_departure(
    p0: np.ndarray, v: np.ndarray, duration: np.ndarray | float, t_from: np.ndarray | float,
    qb: np.ndarray, vb: np.ndarray, tb0: np.ndarray, tb1: np.ndarray, c: np.ndarray,
) -> np.ndarray:
    """Per pair (k,), the earliest departure τ ≥ t_from at which moving p0 → p0 + v·duration avoids motion b.

    p0, v (k, 3) or (3,), duration and t_from (k,) or scalars. Returns t_from where the move already avoids b,
    inf where no delay helps (b stays forever). The colliding departure times form an interval (the projection
    of a convex set), so bisection on its upper end is exact. Clear means not closer than touching (normalised
    1.0): the validator's slack stays free for the rounding of printed times."""
    k = len(tb0)
    pa = np.broadcast_to(np.asarray(p0, dtype=float), (k, 3))
    va = np.broadcast_to(np.asarray(v, dtype=float), (k, 3))
    dur = np.broadcast_to(np.asarray(duration, dtype=float), (k,))
    start = np.broadcast_to(np.asarray(t_from, dtype=float), (k,)).copy()

    def bad(tau: np.ndarray, sel: np.ndarray | slice) -> np.ndarray:
        return min_separation(pa[sel], va[sel], tau, tau + dur[sel], qb[sel], vb[sel], tb0[sel], tb1[sel], c[sel]) < 1

    out = start.copy()
    hit = bad(start, slice(None))
    finite = np.isfinite(tb1)
    out[hit & ~finite] = np.inf
    idx = np.flatnonzero(hit & finite)
    if idx.size:
        lo = start[idx]
        hi = np.maximum(tb1[idx], lo)  # departing when b's motion ends leaves no common time: clear
        for _ in range(_BISECT_STEPS):
            mid = (lo + hi) / 2
            b_mid = bad(mid, idx)
            lo = np.where(b_mid, mid, lo)
            hi = np.where(b_mid, hi, mid)
        out[idx] = hi
    return out
