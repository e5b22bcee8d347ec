"""compiler.seidel answers toppra's stage LPs on each gridpoint's own rows exactly as toppra's seidel wrapper does
on the rows padded to a rectangle (the profile bit for bit), and compiler.timewarp's profile is that one."""

from __future__ import annotations

import numpy as np
from toppra import algorithm, constraint

from compiler import timewarp
from compiler.seidel import Stages
from core.model import Limits


class _Padded(constraint.LinearConstraint):
    """Rows F (N + 1, k, 2) ≤ g at every gridpoint, as toppra's own seidel wrapper takes them."""

    def __init__(self, F: np.ndarray, g: float) -> None:
        super().__init__()
        self.F, self.g = F, g

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):  # type: ignore[no-untyped-def]
        n = len(gridpoints)
        eye = np.broadcast_to(np.eye(2), (n, 2, 2))
        return eye[:, 0], eye[:, 1], np.zeros((n, 2)), self.F, np.full(self.F.shape[:2], self.g), None, None


def _path(seed: int, drones: int = 40, steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(size=(drones, steps * 7 + 1, 3)) * 0.05, axis=1)
    ctrl = np.stack([pts[:, 7 * s:7 * s + 8] for s in range(steps)], axis=1).transpose(0, 1, 3, 2)
    return ctrl, rng.uniform(0.2, 0.6, steps)


def _profiles(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """ṡ from toppra's seidel wrapper on the padded rows and from Stages, on rows of a varying number of drones per
    gridpoint (one gridpoint with every drone: the padding is wide)."""
    ctrl, d = _path(seed)
    lim = Limits(1.0, 2.0)
    path = timewarp.StackedPath(ctrl, d)
    grid = np.concatenate([(path.boundaries[:-1, None] + d[:, None] * np.arange(4)[None, :] / 4).reshape(-1),
                           [path.boundaries[-1]]])
    n = len(grid)
    d1, d2 = path(grid, 1).reshape(n, -1, 3), path(grid, 2).reshape(n, -1, 3)
    rng = np.random.default_rng(seed)
    active = rng.random((n, ctrl.shape[0])) < 0.1
    active[n // 3] = True
    delta = np.concatenate([np.diff(grid), [0.0]])
    rows = timewarp._stage_rows(d1, d2, active, delta)
    width = rows.width
    F = np.zeros((n, width, 2))
    for i, (lo, k) in enumerate(zip(np.cumsum(rows.per_point) - rows.per_point, rows.per_point, strict=True)):
        F[i, :k] = rows.rows[lo:lo + k]
    speed = timewarp.SpeedNormConstraint(lim.vmax)
    ref = algorithm.TOPPRA([speed, _Padded(F, lim.amax)], path, gridpoints=grid, solver_wrapper="seidel")
    _, sd_ref, _ = ref.compute_parameterization(0.0, 0.0)
    ours = algorithm.TOPPRA([], path, gridpoints=grid, solver_wrapper="seidel")
    ours.solver_wrapper = Stages(grid, rows, lim.amax, speed.compute_constraint_params(path, grid)[-1])
    _, sd, _ = ours.compute_parameterization(0.0, 0.0)
    return np.asarray(sd_ref), np.asarray(sd)


def test_stages_give_toppras_profile_bit_for_bit() -> None:
    for seed in range(3):
        ref, ours = _profiles(seed)
        assert np.all(np.isfinite(ref)) and np.array_equal(ref, ours)
