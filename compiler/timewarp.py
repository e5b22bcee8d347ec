"""The shared time warp: one monotone map from schedule time to flight time for all drones.

Per-drone retiming reorders who passes first and breaks separation (measured in the spec: 1.41 m → 0.27 m), so
every drone uses the same step durations. toppra finds how fast the smoothed motion of all drones together (one
stacked path, one path parameter) can be flown; step boundaries are whole milliseconds, the compressed format's
unit, so poly4d and compressed drones stay on exactly the same clock.
"""

from __future__ import annotations

import logging

import numpy as np
from toppra import algorithm, constraint
from toppra.interpolator import AbstractGeometricPath

from core import bezier
from core.model import Limits

log = logging.getLogger(__name__)

#: toppra grid points per step, tried in turn.
GRID_PER_STEP = (8, 4, 2)
#: Cap on the squared path speed where nobody moves (keeps toppra's LPs bounded).
MAX_PATH_SPEED2 = 1e6


weights = bezier.derivative_weights


class StackedPath(AbstractGeometricPath):
    """All drones' curves, control points ctrl (n, m, 3, 8) over step durations (m,), as one path of 3n dof."""

    def __init__(self, ctrl: np.ndarray, durations: np.ndarray) -> None:
        self._ctrl = np.transpose(ctrl, (1, 0, 2, 3))  # (m, n, 3, 8)
        self._d = np.asarray(durations, dtype=float)
        self._t = np.concatenate([[0.0], np.cumsum(self._d)])

    @property
    def dof(self) -> int:
        return self._ctrl.shape[1] * 3

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, self._t[-1]])

    @property
    def boundaries(self) -> np.ndarray:
        return self._t

    def __call__(self, path_positions: float | np.ndarray, order: int = 0) -> np.ndarray:
        ss = np.atleast_1d(np.asarray(path_positions, dtype=float))
        k = np.clip(np.searchsorted(self._t, ss, side="right") - 1, 0, len(self._d) - 1)
        u = np.clip((ss - self._t[k]) / self._d[k], 0.0, 1.0)
        w = weights(u, order) / self._d[k, None] ** order  # (N, 8)
        out = np.einsum("snaj,sj->sna", self._ctrl[k], w).reshape(len(ss), -1)
        return out[0] if np.ndim(path_positions) == 0 else out


class SpeedNormConstraint(constraint.LinearConstraint):
    """|v_i| ≤ vmax for every drone i (exact Euclidean norm): x = ṡ² ≤ vmax² / max_i |X_i'(s)|²."""

    def __init__(self, vmax: float) -> None:
        super().__init__()
        self.vmax = vmax

    def compute_constraint_params(self, path: AbstractGeometricPath, gridpoints: np.ndarray, *args, **kwargs):
        d = path(gridpoints, 1).reshape(len(gridpoints), -1, 3)
        peak = np.max(np.sum(d**2, axis=2), axis=1)
        ub = np.minimum(self.vmax**2 / np.maximum(peak, 1e-300), MAX_PATH_SPEED2)
        return None, None, None, None, None, None, np.stack([np.zeros_like(ub), ub], axis=1)


def toppra_durations(ctrl: np.ndarray, durations: np.ndarray, limits: Limits) -> np.ndarray | None:
    """Time-optimal flight duration of every step for the stacked path (None if toppra fails at every grid).

    Speed is the exact per-drone norm; acceleration is bounded per axis by amax (a relaxation of the norm: the
    result is a lower bound, the compiler's final uniform stretch restores |a| ≤ amax). toppra's reachability
    sets fail now and then on large stacked paths (FailUncontrollable); a coarser grid is then tried."""
    path = StackedPath(ctrl, durations)
    acc = constraint.JointAccelerationConstraint(
        np.full(path.dof, limits.amax), discretization_scheme=constraint.DiscretizationType.Collocation
    )
    t = path.boundaries
    for per_step in GRID_PER_STEP:
        frac = np.arange(per_step) / per_step
        grid = np.concatenate([(t[:-1, None] + durations[:, None] * frac[None, :]).reshape(-1), [t[-1]]])
        instance = algorithm.TOPPRA([SpeedNormConstraint(limits.vmax), acc], path, gridpoints=grid,
                                    solver_wrapper="seidel")
        _, sd, _ = instance.compute_parameterization(0.0, 0.0)
        if sd is None or np.any(~np.isfinite(sd)):
            log.info("toppra: %s with %d grid points per step", instance.problem_data.return_code, per_step)
            continue
        dt = 2 * np.diff(grid) / np.maximum(sd[:-1] + sd[1:], 1e-12)  # constant path acceleration in between
        if np.all(np.isfinite(dt)):
            return dt.reshape(-1, per_step).sum(axis=1)
    log.warning("toppra found no parametrisation; the plan keeps the uniform stretch")
    return None
