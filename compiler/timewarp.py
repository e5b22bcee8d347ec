"""The shared time warp: one monotone map from schedule time to flight time for all drones.

Per-drone retiming reorders who passes first and breaks separation (measured in the spec: 1.41 m → 0.27 m), so
every drone uses the same step durations. toppra finds how fast the smoothed motion of all drones together (one
stacked path, one path parameter) can be flown; step boundaries are whole milliseconds, the compressed format's
unit, so poly4d and compressed drones stay on exactly the same clock.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from toppra import algorithm, constraint
from toppra.interpolator import AbstractGeometricPath

from compiler.seidel import StageRows, Stages
from core import bezier
from core.model import Limits

log = logging.getLogger(__name__)

#: toppra grid points per step, tried in turn.
GRID_PER_STEP = (8, 4, 2)
#: Cap on the squared path speed where nobody moves (keeps toppra's LPs bounded).
MAX_PATH_SPEED2 = 1e6
#: Sides of the polygon that stands for the disc |a| ≤ amax in toppra's acceleration rows.
SIDES = 16
#: toppra first runs on the drones that can bind hardest at each gridpoint, this many; rounds adding the
#: drones its answer breaks (CUT_TOL of amax).
FIRST_DRONES = 4
CUT_ROUNDS = 8
CUT_TOL = 1e-6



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
        w = bezier.derivative_weights(u, order) / self._d[k, None] ** order  # (N, 8)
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


def disc_rows(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Rows (…, SIDES, 2) on (u, x) = (s̈, ṡ²) whose values ≤ amax stand for |X'·u + X''·x| ≤ amax, from path
    derivatives d1 = X', d2 = X'' (…, 3).

    The acceleration lies in the plane spanned by X' and X''; in an orthonormal basis (e1, e2) of that plane
    |a| ≤ amax is a disc and the SIDES tangent lines cos θ·(e1·a) + sin θ·(e2·a) ≤ amax enclose it: a relaxation
    by at most 1/cos(π/SIDES) − 1 (2 % of amax at 16 sides)."""
    p1 = np.linalg.norm(d1, axis=-1)  # e1 = X'/|X'| (any unit vector where X' = 0)
    e1 = d1 / np.maximum(p1, 1e-300)[..., None]
    r1 = np.where(p1 > 0, np.sum(d2 * e1, axis=-1), 0.0)
    r2 = np.sqrt(np.maximum(np.sum(d2**2, axis=-1) - r1**2, 0.0))
    theta = 2 * np.pi * np.arange(SIDES) / SIDES
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * p1[..., None], c * r1[..., None] + s * r2[..., None]], axis=-1)


def toppra_durations(ctrl: np.ndarray, durations: np.ndarray, limits: Limits) -> np.ndarray | None:
    """Time-optimal flight duration of every step for the stacked path under a relaxation of the limits, fast
    (None if toppra fails at every grid): the retiming seed of the default's time stages.

    Speed is the exact per-drone norm; acceleration is bounded per axis by amax (up to √2 too fast where two axes
    accelerate at once) at the gridpoints only (collocation): the result is optimistic, the compiler's stretches
    restore |a| ≤ amax. `optimal_durations` is the optimum under the verifier's limits. toppra's reachability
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


def optimal_durations(ctrl: np.ndarray, durations: np.ndarray, limits: Limits) -> np.ndarray | None:
    """Time-optimal flight duration of every step under the verifier's limits (toppra_profile; None if it fails)."""
    prof = toppra_profile(ctrl, durations, limits)
    return None if prof is None else np.diff(prof.at(np.concatenate([[0.0], np.cumsum(durations)])))


@dataclass(frozen=True, eq=False)
class Profile:
    """toppra's time-optimal parametrisation: flight time t (N,) at path positions s (N,) (schedule time), with
    constant path acceleration between them."""

    s: np.ndarray
    t: np.ndarray
    sd: np.ndarray  # ṡ at s

    def at(self, s: np.ndarray) -> np.ndarray:
        """Flight time at path positions s (within [s[0], s[-1]])."""
        return np.interp(s, self.s, self.t)

    def position(self, t: np.ndarray) -> np.ndarray:
        """Path position s at flight times t (exact for constant path acceleration between gridpoints)."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        dt = np.clip(t - self.t[k], 0.0, self.t[k + 1] - self.t[k])
        ds = self.s[k + 1] - self.s[k]
        u = (self.sd[k + 1] ** 2 - self.sd[k] ** 2) / (2 * ds)  # path acceleration
        return np.minimum(self.s[k] + self.sd[k] * dt + 0.5 * u * dt**2, self.s[k + 1])


def _stage_rows(d1: np.ndarray, d2: np.ndarray, active: np.ndarray, delta: np.ndarray) -> StageRows:
    """The |a| rows of the `active` drones (N+1, drones) at both ends of every stage, gridpoint by gridpoint
    (2·SIDES per drone, in drone order), from the path's derivatives d1, d2 (N+1, drones, 3) at the gridpoints,
    Δ = delta apart; toppra's rectangle would pad every gridpoint to the widest."""
    n = len(d1)
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    gi, di = np.nonzero(active)
    here = disc_rows(d1[gi, di], d2[gi, di])  # (r, S, 2) at s_i
    ahead = disc_rows(d1[nxt[gi], di], d2[nxt[gi], di])  # at s_{i+1}, in (u_i, x_i): x_{i+1} = x_i + 2Δ_i u_i
    ahead = np.stack([ahead[..., 0] + 2 * delta[gi, None] * ahead[..., 1], ahead[..., 1]], axis=-1)
    per = active.sum(axis=1)
    rows = np.concatenate([here, ahead], axis=1).reshape(-1, 2)
    return StageRows(rows, per * 2 * SIDES, max(int(per.max()), 1) * 2 * SIDES)


def toppra_profile(ctrl: np.ndarray, durations: np.ndarray, limits: Limits) -> Profile | None:
    """Time-optimal parametrisation of the stacked path (None if toppra fails at every grid).

    The limits are the verifier's, per drone: |v| ≤ vmax exactly, |a| ≤ amax as the SIDES tangent lines around
    the disc of reachable accelerations (disc_rows: within 1 % of the optimum, never slower than it). Each stage
    keeps its path acceleration u_i up to the next gridpoint, so the rows hold at both ends of every stage
    (toppra's interpolation scheme: checking only at gridpoints lets a path that starts at rest jump to full
    speed). Rows are added as needed: toppra runs on the drones that bind so far, the result is checked against
    every drone's rows, and the drones it breaks join (the last of CUT_ROUNDS rounds takes every drone; the answer
    breaks no row, so it is the optimum of the whole set). toppra's reachability sets fail now and then on large
    stacked paths (FailUncontrollable); a coarser grid is then tried."""
    path = StackedPath(ctrl, durations)
    t = path.boundaries
    for per_step in GRID_PER_STEP:
        frac = np.arange(per_step) / per_step
        grid = np.concatenate([(t[:-1, None] + durations[:, None] * frac[None, :]).reshape(-1), [t[-1]]])
        n = len(grid)
        d1 = path(grid, 1).reshape(n, -1, 3)
        d2 = path(grid, 2).reshape(n, -1, 3)
        delta = np.concatenate([np.diff(grid), [0.0]])
        nxt = np.minimum(np.arange(n) + 1, n - 1)
        reach = np.linalg.norm(d1, axis=2) + np.linalg.norm(d2, axis=2)  # (N+1, drones): how hard each can bind
        active = np.zeros(reach.shape, dtype=bool)
        active[np.arange(n)[:, None], np.argsort(-reach, axis=1)[:, :FIRST_DRONES]] = True
        active &= reach > 0
        speed = SpeedNormConstraint(limits.vmax).compute_constraint_params(path, grid)[-1]
        sd = None
        for r in range(CUT_ROUNDS):
            if r == CUT_ROUNDS - 1:  # the last round: every drone's rows
                active = reach > 0
            # toppra's algorithm on its own stage LPs over each gridpoint's rows (compiler.seidel: the same
            # answers as its seidel wrapper on the padded rows, without copying the padding)
            instance = algorithm.TOPPRA([], path, gridpoints=grid, solver_wrapper="seidel")
            instance.solver_wrapper = Stages(grid, _stage_rows(d1, d2, active, delta), limits.amax, speed)
            sdd, sd, _ = instance.compute_parameterization(0.0, 0.0)
            if sd is None or np.any(~np.isfinite(sd)):
                log.info("toppra: %s with %d grid points per step", instance.problem_data.return_code, per_step)
                sd = None
                break
            u = np.concatenate([sdd, [0.0]])
            x = np.asarray(sd) ** 2
            acc = np.maximum(np.linalg.norm(d1 * u[:, None, None] + d2 * x[:, None, None], axis=2),
                             np.linalg.norm(d1[nxt] * u[:, None, None] + d2[nxt] * (x + 2 * delta * u)[:, None, None],
                                            axis=2))
            broken = acc > limits.amax * (1 + CUT_TOL)  # the true norm: a drone inside its polygon may show here
            log.debug("toppra: %d more drone rows", int((broken & ~active).sum()))
            if not np.any(broken & ~active) or r == CUT_ROUNDS - 1:
                break
            active |= broken
        if sd is None:
            continue
        dt = 2 * np.diff(grid) / np.maximum(sd[:-1] + sd[1:], 1e-12)  # constant path acceleration in between
        if np.all(np.isfinite(dt)):
            return Profile(grid, np.concatenate([[0.0], np.cumsum(dt)]), np.asarray(sd, dtype=float))
    log.warning("toppra found no parametrisation; the plan keeps the uniform stretch")
    return None
