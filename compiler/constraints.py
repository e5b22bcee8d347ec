"""The smoothing QP's constraints as small objects: each gives its rows lo ≤ A x ≤ hi for a frame of pieces.

Every constraint holds for the whole continuous pieces (convex hull of Bézier control points) and is built from
the schedule alone, so the seed (layout.Frame.seed) satisfies every row of Rest, Continuity, Corridor and
Halfspaces for any layout and durations, and every row of Relative once the layout is refined where it does not
(`violated`). Rows are sparse triplets; the QP stacks them (smooth.assemble).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from compiler.corridor import Corridors
from compiler.layout import Frame
from compiler.relative import Units
from core import bezier

_P = bezier.SIZE
#: Derivatives held at zero at both ends (velocity and acceleration: a hovering drone; its jerk may start at once).
REST = 2
#: Continuity order at joints: C³ (position, velocity, acceleration, jerk), the natural maximum for degree 7 with
#: free joints and what the Mellinger controller's feed-forward uses.
CONTINUITY = 3
#: A row counts as satisfied within this (rows are scaled to unit largest coefficient, metres or scaled units).
FEAS_TOL = 1e-7


@dataclass(frozen=True, eq=False)
class Rows:
    """Sparse rows: entries (row, col, val), bounds lo, hi (r,), and `tag` (r,): which item of the constraint."""

    row: np.ndarray
    col: np.ndarray
    val: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    tag: np.ndarray

    @property
    def n_rows(self) -> int:
        return len(self.lo)

    def values(self, x: np.ndarray) -> np.ndarray:
        """A x for these rows."""
        return np.bincount(self.row, weights=self.val * x[self.col], minlength=self.n_rows)

    def violated(self, x: np.ndarray, tol: float = FEAS_TOL) -> np.ndarray:
        """Rows (bool, r) that x breaks by more than tol."""
        ax = self.values(x)
        return (ax < self.lo - tol) | (ax > self.hi + tol)


def empty_rows() -> Rows:
    z = np.zeros(0)
    zi = np.zeros(0, dtype=np.int64)
    return Rows(zi, zi, z, z, z, zi)


class Constraint(Protocol):
    """A family of linear rows over a frame's control points."""

    def rows(self, fr: Frame) -> Rows: ...


def _var(fr: Frame, piece: np.ndarray, point: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return piece * (_P * 3) + point * 3 + axis  # fr.var0[piece], without the gather


class Rest:
    """Start and goal at rest: the first and last REST + 1 control points of a drone at its start / goal."""

    def rows(self, fr: Frame) -> Rows:
        pd = fr.piece_drone
        head = np.flatnonzero(np.concatenate([[True], pd[1:] != pd[:-1]]))
        tail = np.flatnonzero(np.concatenate([pd[1:] != pd[:-1], [True]]))
        pts = np.arange(REST + 1)
        items = [(head, pts, fr.x0[head]), (tail, _P - 1 - pts, fr.x1[tail])]
        cols, vals = [], []
        for pieces, point, pos in items:
            p, pt, a = np.meshgrid(pieces, point, np.arange(3), indexing="ij")
            cols.append(_var(fr, p, pt, a).reshape(-1))
            vals.append(np.broadcast_to(pos[:, None, :], p.shape).reshape(-1))
        col = np.concatenate(cols)
        b = np.concatenate(vals)
        r = np.arange(len(col))
        return Rows(r, col, np.ones(len(col)), b, b, fr.piece_drone[col // (_P * 3)])


class Continuity:
    """C^CONTINUITY at every joint between consecutive pieces of a drone, in flight time (row-normalised)."""

    def rows(self, fr: Frame) -> Rows:
        pd = fr.piece_drone
        left = np.flatnonzero(pd[1:] == pd[:-1])
        right = left + 1
        if len(left) == 0:
            return empty_rows()
        parts_r, parts_c, parts_v = [], [], []
        row = 0
        for d in range(CONTINUITY + 1):
            s_row, e_row = bezier.end_derivative_rows(d)
            coef = np.concatenate([e_row[None, :] / fr.T[left, None] ** d, -s_row[None, :] / fr.T[right, None] ** d],
                                  axis=1)  # (J, 16)
            coef /= np.abs(coef).max(axis=1, keepdims=True)
            piece = np.concatenate([np.repeat(left[:, None], _P, 1), np.repeat(right[:, None], _P, 1)], axis=1)
            point = np.tile(np.arange(2 * _P) % _P, (len(left), 1))
            nz = coef != 0
            for ax in range(3):
                rows = row + np.arange(len(left))
                row += len(left)
                parts_r.append(np.broadcast_to(rows[:, None], nz.shape)[nz])
                parts_c.append(_var(fr, piece[nz], point[nz], np.full(int(nz.sum()), ax)))
                parts_v.append(coef[nz])
        z = np.zeros(row)
        return Rows(np.concatenate(parts_r), np.concatenate(parts_c), np.concatenate(parts_v), z, z,
                    np.tile(pd[left], (CONTINUITY + 1) * 3))


@dataclass(frozen=True, eq=False)
class Corridor:
    """All control points of a piece inside its first step's corridor box (rows only where the arena binds)."""

    corr: Corridors
    seg_lo: np.ndarray  # (n, m, 3) the scheduled action segments' bounding boxes
    seg_hi: np.ndarray

    def rows(self, fr: Frame) -> Rows:
        i, s = fr.piece_drone, fr.first
        lo, hi = self.corr.lo[i, s], self.corr.hi[i, s]
        grow = self.corr.radius
        binding = (lo > self.seg_lo[i, s] - grow + 1e-9) | (hi < self.seg_hi[i, s] + grow - 1e-9)  # (K, 3)
        k, a = np.nonzero(binding)
        p = np.repeat(k, _P)
        pt = np.tile(np.arange(_P), len(k))
        aa = np.repeat(a, _P)
        col = _var(fr, p, pt, aa)
        return Rows(np.arange(len(col)), col, np.ones(len(col)), lo[p, aa], hi[p, aa], i[p])


@dataclass(frozen=True, eq=False)
class Halfspaces:
    """nrm · P_l ≥ off for all 8 control points of every piece whose first step has the halfspace (obstacles, tube)."""

    corr: Corridors

    def rows(self, fr: Frame) -> Rows:
        c = self.corr
        piece = fr.step_piece[c.hs_drone, c.hs_step]
        starts = piece >= 0
        starts[starts] = fr.first[piece[starts]] == c.hs_step[starts]
        h = np.flatnonzero(starts)
        p = np.repeat(piece[h], _P * 3)
        pt = np.tile(np.repeat(np.arange(_P), 3), len(h))
        a = np.tile(np.arange(3), len(h) * _P)
        col = _var(fr, p, pt, a)
        val = c.hs_normal[h][:, None, :].repeat(_P, axis=1).reshape(-1)
        r = np.repeat(np.arange(len(h) * _P), 3)
        off = np.repeat(c.hs_offset[h], _P)
        return Rows(r, col, val, off, np.full(len(off), np.inf), np.repeat(c.hs_drone[h], _P))


@dataclass(frozen=True, eq=False)
class Relative:
    """Every unit's halfspace w · (S_j P_j − S_i P_i)_l ≥ rhs on the relative control points of the two drones'
    sub-curves over each sub-interval of the unit where both stay in one piece (a drone outside its window holds a
    fixed point: its side moves to the bounds). `tag` = unit index."""

    units: Units
    hold: np.ndarray  # (n, m, 3) where each drone is at each step (its fixed point outside its window)

    def _subintervals(self, fr: Frame) -> tuple[np.ndarray, ...] | None:
        """Per sub-interval: unit, first step, end step, and the frame piece of drone i and j there (−1: holds)."""
        u = self.units
        sp = fr.step_piece
        sel = np.flatnonzero((sp[u.i, u.s0] >= 0) | (sp[u.j, u.s0] >= 0))
        if len(sel) == 0:
            return None
        # expand the units into their steps; a sub-interval starts where either drone's piece changes
        lens = u.s1[sel] - u.s0[sel]
        unit = np.repeat(sel, lens)
        step = np.arange(len(unit)) - np.repeat(np.cumsum(lens) - lens, lens) + u.s0[unit]
        pi, pj = sp[u.i[unit], step], sp[u.j[unit], step]
        start = np.ones(len(unit), dtype=bool)
        start[1:] = (unit[1:] != unit[:-1]) | (pi[1:] != pi[:-1]) | (pj[1:] != pj[:-1])
        first = np.flatnonzero(start)
        last = np.concatenate([first[1:], [len(unit)]]) - 1
        return unit[first], step[first], step[last] + 1, pi[first], pj[first]

    def _sides(self, fr: Frame, sub: tuple[np.ndarray, ...]):
        """Per side (−1 for drone i, +1 for j): sub-intervals with pieces, their split matrices, and the holders."""
        unit_s, s0, s1, pi, pj = sub
        u = self.units
        for who, piece, sign in ((u.i[unit_s], pi, -1.0), (u.j[unit_s], pj, 1.0)):
            k = np.flatnonzero(piece >= 0)
            f0, f1 = fr.fractions(piece[k], s0[k], s1[k])
            split = bezier.split_matrices(np.clip(f0, 0, 1), np.clip(f1, 0, 1))  # (k, 8 rows, 8 points)
            fixed = np.flatnonzero(piece < 0)
            yield sign, k, piece[k], split, fixed, self.hold[who[fixed], s0[fixed]]

    def points(self, fr: Frame, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The relative control points (q, 8, 3) of solution x over every sub-interval, and each one's unit."""
        sub = self._subintervals(fr)
        if sub is None:
            return np.zeros(0, dtype=np.int64), np.zeros((0, _P, 3))
        pts = np.zeros((len(sub[0]), _P, 3))
        xs = x.reshape(-1, _P, 3)
        for sign, k, piece, split, fixed, held in self._sides(fr, sub):
            pts[k] += sign * np.einsum("klm,kma->kla", split, xs[piece])
            pts[fixed] += sign * held[:, None, :]
        return sub[0], pts

    def rows(self, fr: Frame) -> Rows:
        u = self.units
        sub = self._subintervals(fr)
        if sub is None:
            return empty_rows()
        unit_s = sub[0]
        w = u.w[unit_s]  # (q, 3)
        nq = len(unit_s)
        rows_r, rows_c, rows_v = [], [], []
        const = np.zeros(nq)
        for sign, k, piece, split, fixed, held in self._sides(fr, sub):
            if len(k):
                coef = sign * split[:, :, :, None] * w[k][:, None, None, :]  # (k, 8, 8, 3)
                row = np.broadcast_to((k[:, None] * _P + np.arange(_P))[:, :, None, None], coef.shape)
                col = _var(fr, np.broadcast_to(piece[:, None, None, None], coef.shape),
                           np.broadcast_to(np.arange(_P)[None, None, :, None], coef.shape),
                           np.broadcast_to(np.arange(3)[None, None, None, :], coef.shape))
                nz = np.abs(coef) > 1e-14
                rows_r.append(row[nz])
                rows_c.append(col[nz])
                rows_v.append(coef[nz])
            if len(fixed):  # a holding drone: its fixed point moves to the bound
                const[fixed] += sign * np.einsum("qk,qk->q", w[fixed], held)
        lo = np.repeat(u.rhs[unit_s] - const, _P)
        return Rows(np.concatenate(rows_r), np.concatenate(rows_c), np.concatenate(rows_v), lo,
                    np.full(nq * _P, np.inf), np.repeat(unit_s, _P))
