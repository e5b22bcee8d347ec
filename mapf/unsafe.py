"""Unsafe intervals (continuous-time CBS, Andreychuk et al. 2019/2022): one collision forbids a whole family.

Two agents' actions on a roadmap collide or not depending only on the two edges (or vertices) and on their start
times; so a collision between agent a's action on one edge and agent b's on another rules out every pair of the
two agents' actions there whose timing collides as well:

- move / move: a departs u→v at τa, b departs x→y at τb: they collide iff τa − τb lies in one open interval
  (the colliding set in (t, τ) is convex, see `core.motion.clear_departure`, so its projection is an interval);
- move / stationary: a's move comes within the envelope around b's vertex during one window (s0, s1) after its
  departure; they collide iff that window overlaps b's wait (or stay) there;
- stationary / stationary at two vertices too close: they collide iff the two waits overlap in time.

A family is a rule on the start and end times of the two agents' actions on those edges, so it covers the decision
diagram's nodes that exist and every node a rebuild adds later. The intervals depend only on relative geometry,
which a lattice repeats everywhere: they are cached by it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.motion import clear_departure

#: Interval ends are moved inward by this (s): pairs that only touch at an end are not forbidden.
EDGE_EPS = 1.0e-7
#: Geometry is rounded to this many decimals in the cache key (nm, ns: far below any tolerance).
_ROUND = 9


@dataclass(frozen=True)
class Motion:
    """An action as a linear motion: p0 at t0 with a velocity until t1 (inf: staying at the goal forever)."""

    p0: np.ndarray
    vel: np.ndarray
    t0: float
    t1: float
    moving: bool


@dataclass(frozen=True)
class Family:
    """A rule forbidding pairs of actions of agents a and b.

    kind "mm": a's moves on edge ea and b's moves on eb with τa − τb in (lo, hi);
    kind "ms": a's moves on ea and b's waits and stays at vertex eb[0] overlapping (τa + lo, τa + hi);
    kind "ss": a's waits and stays at ea[0] and b's at eb[0] overlapping in time."""

    kind: str
    a: int
    ea: tuple[int, int]
    b: int
    eb: tuple[int, int]
    lo: float
    hi: float


def _key(*parts: object) -> tuple[object, ...]:
    out: list[object] = []
    for p in parts:
        if isinstance(p, np.ndarray):
            out.extend(np.round(p, _ROUND).tolist())
        elif isinstance(p, float):
            out.append(round(p, _ROUND))
        else:
            out.append(p)
    return tuple(out)


class UnsafeIntervals:
    """Families of collisions, with their intervals cached by relative geometry."""

    def __init__(self) -> None:
        self._cache: dict[tuple[object, ...], tuple[float, float]] = {}
        self.hits = 0

    def family(self, a: int, ea: tuple[int, int], ma: Motion, b: int, eb: tuple[int, int], mb: Motion,
               c: np.ndarray) -> Family:
        """The family of a collision between motion ma (agent a on edge ea) and mb (b on eb); c is the pair's
        separation radii scaled by the collision limit (a normalised distance below 1 collides)."""
        if ma.moving and mb.moving:
            lo, hi = self._move_move(ma, mb, c)
            return Family("mm", a, ea, b, eb, lo, hi)
        if ma.moving or mb.moving:
            if not ma.moving:
                a, ea, ma, b, eb, mb = b, eb, mb, a, ea, ma
            lo, hi = self._window(ma, mb.p0, c)
            return Family("ms", a, ea, b, eb, lo, hi)
        return Family("ss", a, ea, b, eb, 0.0, 0.0)

    def _move_move(self, ma: Motion, mb: Motion, c: np.ndarray) -> tuple[float, float]:
        """Open interval of τa − τb over which the two moves collide."""
        da, db = ma.t1 - ma.t0, mb.t1 - mb.t0
        key = _key("mm", mb.p0 - ma.p0, ma.vel * da, mb.vel * db, da, db, c)
        got = self._cache.get(key)
        if got is not None:
            self.hits += 1
            return got
        one, cc, rel = np.ones(1), c[None, :], ma.t0 - mb.t0
        # The earliest clear departure of a after the observed one, b departing at 0 ...
        hi = clear_departure(ma.p0, ma.vel, da, rel, mb.p0[None], mb.vel[None], 0.0 * one, db * one, cc)[0]
        # ... and backwards in time (t → −t), the latest clear one before it.
        pa_end, pb_end = ma.p0 + ma.vel * da, mb.p0 + mb.vel * db
        back = clear_departure(pa_end, -ma.vel, da, -(rel + da), pb_end[None], -mb.vel[None], -db * one,
                               0.0 * one, cc)[0]
        got = (float(-back - da), float(hi))
        self._cache[key] = got
        return got

    def _window(self, ma: Motion, p: np.ndarray, c: np.ndarray) -> tuple[float, float]:
        """Times after departure during which the move ma is within the envelope around the point p."""
        d = ma.t1 - ma.t0
        key = _key("ms", p - ma.p0, ma.vel * d, d, c)
        got = self._cache.get(key)
        if got is not None:
            self.hits += 1
            return got
        x, w = (ma.p0 - p) / c, ma.vel / c
        ww, xw, xx = float(w @ w), float(x @ w), float(x @ x)
        disc = xw * xw - ww * (xx - 1.0)
        if ww <= 0 or disc <= 0:
            got = (0.0, d) if xx < 1.0 else (0.0, 0.0)
        else:
            root = float(np.sqrt(disc))
            got = (max((-xw - root) / ww, 0.0), min((-xw + root) / ww, d))
        self._cache[key] = got
        return got


def family_pairs(f: Family, a_times: tuple[np.ndarray, np.ndarray], b_times: tuple[np.ndarray, np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i, j) into a's and b's actions on the family's edges that the family forbids; a_times and b_times
    are (start, end) times of each side's actions there (moves: departure, arrival; stays: inf at the goal)."""
    (sa, ea), (sb, eb) = a_times, b_times
    if f.kind == "mm":
        diff = sa[:, None] - sb[None, :]
        hit = (diff > f.lo + EDGE_EPS) & (diff < f.hi - EDGE_EPS)
    elif f.kind == "ms":
        hit = ((sa[:, None] + f.lo < eb[None, :] - EDGE_EPS) & (sb[None, :] < sa[:, None] + f.hi - EDGE_EPS)
               & (f.hi - f.lo > 2 * EDGE_EPS))
    else:
        hit = (sa[:, None] < eb[None, :] - EDGE_EPS) & (sb[None, :] < ea[:, None] - EDGE_EPS)
    i, j = np.nonzero(hit)
    return i, j
