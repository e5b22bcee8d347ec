"""Piece layouts: which global steps start a new polynomial piece of each drone, and the seed that is feasible.

A drone's pieces cover its window (first move to last move) and never span two actions. The coarsest layout cuts
only where the drone's own action changes; `refine` adds the cuts of a pair's partner inside the units whose
relative constraint the seed breaks. The seed flies every piece rest-to-rest along its scheduled segment, so it is
C³ for any durations; when both drones of a unit have exactly the unit's piece boundaries inside it, their seeds
share one time profile there and their relative control points lie on the scheduled relative segment — feasible
for the unit's halfspace. Cutting every drone at every step is therefore always feasible (the refinement's end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.grid import StepGrid
from compiler.relative import Units
from core import bezier

_P = bezier.SIZE
#: The seed's profile in every piece: rest-to-rest degree 7 (35u⁴ − 84u⁵ + 70u⁶ − 20u⁷), zero velocity,
#: acceleration and jerk at both ends.
SEED = np.array([0, 0, 0, 0, 1, 1, 1, 1], dtype=float)


@dataclass(frozen=True, eq=False)
class Layout:
    """cuts (n, m) bool: step s starts a new piece of drone i (True at its window's first step); only in windows."""

    cuts: np.ndarray
    active: np.ndarray

    @property
    def n_pieces(self) -> np.ndarray:
        return self.cuts.sum(axis=1)

    def piece_of(self) -> np.ndarray:
        """(n, m) each window step's piece index within its drone (−1 outside the window)."""
        return np.where(self.active, np.cumsum(self.cuts, axis=1) - 1, -1)


def coarsest(grid: StepGrid) -> Layout:
    """One piece per action inside each drone's window."""
    act = grid.active
    cuts = act.copy()
    cuts[:, 1:] &= ~act[:, :-1] | (grid.action[:, 1:] != grid.action[:, :-1])
    return Layout(cuts, act)


def refine(layout: Layout, units: Units, bad: np.ndarray) -> Layout:
    """Cut both drones of each bad unit at the unit's ends and at each other's cuts inside it."""
    cuts = layout.cuts.copy()
    act = layout.active
    m = cuts.shape[1]
    for k in np.flatnonzero(bad).tolist():
        i, j, s0, s1 = int(units.i[k]), int(units.j[k]), int(units.s0[k]), int(units.s1[k])
        inner = cuts[i, s0:s1] | cuts[j, s0:s1]
        inner[0] = True
        cuts[i, s0:s1] |= inner
        cuts[j, s0:s1] |= inner
        if s1 < m:
            cuts[i, s1] = True
            cuts[j, s1] = True
    return Layout(cuts & act, act)


@dataclass(frozen=True, eq=False)
class Frame:
    """The pieces of a set of drones laid out for one QP, at given step durations (flight time).

    Pieces are numbered 0..K−1 over the frame's drones in order; piece k has control points x[var0[k] + 3·l + a]
    (l = control point, a = axis). first/last: its first and last global step; t0, T: start (flight time) and
    duration; x0, x1: scheduled positions at its ends (the seed flies between them rest-to-rest)."""

    drones: np.ndarray
    piece_drone: np.ndarray
    first: np.ndarray
    last: np.ndarray
    t0: np.ndarray
    T: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    step_piece: np.ndarray  # (n, m) frame piece index of every window step of the frame's drones, else −1
    times: np.ndarray  # (m + 1,) step boundaries in flight time

    @property
    def n_pieces(self) -> int:
        return len(self.first)

    @property
    def n_vars(self) -> int:
        return self.n_pieces * _P * 3

    @property
    def var0(self) -> np.ndarray:
        return np.arange(self.n_pieces) * _P * 3

    def seed(self) -> np.ndarray:
        """The seed x (n_vars,): every piece rest-to-rest along its scheduled segment."""
        pts = self.x0[:, None, :] + (self.x1 - self.x0)[:, None, :] * SEED[None, :, None]  # (K, 8, 3)
        return pts.reshape(-1)

    def fractions(self, piece: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where steps [s0, s1) lie inside pieces `piece`, as fractions of the pieces' durations."""
        t0 = self.t0[piece]
        return (self.times[s0] - t0) / self.T[piece], (self.times[s1] - t0) / self.T[piece]


def frame(grid: StepGrid, layout: Layout, drones: np.ndarray, durations: np.ndarray) -> Frame:
    """Lay out the pieces of `drones` (sorted indices) at step durations (m,) s."""
    times = np.concatenate([[0.0], np.cumsum(durations)])
    n, m = layout.cuts.shape
    sub = np.zeros((n, m), dtype=bool)
    sub[drones] = True
    cuts = layout.cuts & sub
    di, first = np.nonzero(cuts)  # row-major: drones in order, pieces in time order
    step_piece = np.where(layout.active & sub, np.cumsum(cuts.reshape(-1)).reshape(n, m) - 1, -1)
    ends = np.flatnonzero(np.diff(np.concatenate([step_piece.reshape(-1), [-2]])) != 0)
    flat = step_piece.reshape(-1)
    last_flat = ends[flat[ends] >= 0]
    last = last_flat % m
    return Frame(
        drones=np.asarray(drones),
        piece_drone=di,
        first=first,
        last=last,
        t0=times[first],
        T=times[last + 1] - times[first],
        x0=grid.p0[di, first],
        x1=grid.p1[di, last],
        step_piece=step_piece,
        times=times,
    )


def to_ctrl(fr: Frame, x: np.ndarray) -> dict[int, np.ndarray]:
    """Solution x → per drone its control points (K_i, 4, 8) (yaw 0)."""
    pts = np.transpose(x.reshape(fr.n_pieces, _P, 3), (0, 2, 1))
    out = {}
    for i in fr.drones.tolist():
        k = fr.piece_drone == i
        c = np.zeros((int(k.sum()), 4, _P))
        c[:, :3] = pts[k]
        out[i] = c
    return out
