"""toppra's stage LPs (its seidel solver) on rows that differ in number per gridpoint.

toppra's own seidel wrapper takes every gridpoint's rows as one rectangle, padded to the widest gridpoint, and
copies them row by row in a Python-level loop: on a 200-drone path a few gridpoints where most drones bind pad
every other gridpoint, which carries some four drones' rows, to all of theirs, and that copy was most of
`--fastest`'s time in toppra (compiler/README.md). `Stages` holds each gridpoint's own rows and
answers toppra's stage LPs with toppra's own 2-D and 1-D LPs, giving the same answers bit for bit: padding rows are
always satisfied and never active, so only the order toppra's warm start gives the real rows has to be kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from toppra.solverwrapper.cy_seidel_solverwrapper import solve_lp1d, solve_lp2d

#: toppra's seidel wrapper's bound on u and x at every stage.
_VAR = 1e8


@dataclass(frozen=True, eq=False)
class StageRows:
    """Rows (R, 2) on (u, x), each ≤ g, gridpoint after gridpoint: `per_point` (N + 1,) at each; `width`: the rows of
    the widest gridpoint, to which toppra's own wrapper would pad every gridpoint."""

    rows: np.ndarray
    per_point: np.ndarray
    width: int


class Stages:
    """toppra's solver-wrapper interface (get_no_vars, get_no_stages, get_deltas, solve_stagewise_optim) for the
    rows of `stage_rows` at `gridpoints`, each ≤ g, with x within xbound (N + 1, 2)."""

    def __init__(self, gridpoints: np.ndarray, stage_rows: StageRows, g: float, xbound: np.ndarray) -> None:
        self._deltas = np.diff(gridpoints)
        parts = np.split(stage_rows.rows, np.cumsum(stage_rows.per_point)[:-1])
        self._a = [np.ascontiguousarray(p[:, 0]) for p in parts]
        self._b = [np.ascontiguousarray(p[:, 1]) for p in parts]
        self._c = [np.full(len(p), -g) for p in parts]
        self._padded = 2 + stage_rows.width  # rows of toppra's rectangle: the two next-stage rows, then the rest
        self._x = np.stack([np.maximum(xbound[:, 0], -_VAR), np.minimum(xbound[:, 1], _VAR)], axis=1)
        self._warm = {True: np.zeros(2, dtype=np.int64), False: np.zeros(2, dtype=np.int64)}

    def get_no_vars(self) -> int:
        return 2

    def get_no_stages(self) -> int:
        return len(self._deltas)

    def get_deltas(self) -> np.ndarray:
        return self._deltas

    def setup_solver(self) -> None:
        pass

    def close_solver(self) -> None:
        pass

    def solve_stagewise_optim(self, i: int, H: object, g: np.ndarray, *bounds: float) -> list[float]:
        """min (u, x)·g at stage i within its rows and `bounds` = (x_min, x_max, x_next_min, x_next_max):
        x_min ≤ x ≤ x_max, x_next_min ≤ x + 2Δu ≤ x_next_max (NaN: unbounded); [NaN, NaN] when infeasible
        (toppra's seidelWrapper.solve_stagewise_optim; toppra passes the four bounds positionally)."""
        x_min, x_max, x_next_min, x_next_max = bounds
        low = np.array([-_VAR, self._x[i, 0] if np.isnan(x_min) else max(self._x[i, 0], x_min)])
        high = np.array([_VAR, self._x[i, 1] if np.isnan(x_max) else min(self._x[i, 1], x_max)])
        if i < len(self._deltas):
            d = self._deltas[i]
            lo = (0.0, 0.0, -1.0) if np.isnan(x_next_min) else (-2 * d, -1.0, x_next_min)
            hi = (0.0, 0.0, -1.0) if np.isnan(x_next_max) else (2 * d, 1.0, -x_next_max)
        else:
            lo = hi = (0.0, 0.0, -1.0)
        a = np.concatenate([[lo[0], hi[0]], self._a[i]])
        b = np.concatenate([[lo[1], hi[1]], self._b[i]])
        c = np.concatenate([[lo[2], hi[2]], self._c[i]])
        warm = self._warm[bool(g[1] > 0)]
        if x_min == x_max:  # x fixed (toppra's forward pass): an LP in u alone, as toppra solves it
            result, _, u, row = solve_lp1d(np.array([-g[0], -g[1] * x_min]), a, b * x_min + c, low[0], high[0])
            if result == 0:
                return [np.nan, np.nan]
            warm[0] = row
            return [float(u), float(x_min)]
        result, _, var, active = solve_lp2d(np.array([-g[0], -g[1], 0.0]), a, b, c, low, high,
                                            self._order(warm, len(a)))
        if result == 0:
            return [np.nan, np.nan]
        warm[:] = active
        return [float(var[0]), float(var[1])]

    def _order(self, warm: np.ndarray, rows: int) -> np.ndarray:
        """The warm start that orders this stage's real rows as toppra's padded rectangle would: there rows
        (warm[1], warm[0]) go first when both lie in the rectangle, a padding row among them ignored."""
        w0, w1 = int(warm[0]), int(warm[1])
        if not (0 <= w0 < self._padded and 0 <= w1 < self._padded and w0 != w1):
            return warm.copy()
        real = [w for w in (w1, w0) if w < rows]
        if len(real) == 2:
            return warm.copy()
        if not real:
            return np.array([-1, -1], dtype=np.int64)
        first = real[0]
        return np.array([1 if first == 0 else 0, first], dtype=np.int64)  # [first, then the rest in order]
