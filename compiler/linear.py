"""Linear baseline: the schedule itself as constant-velocity pieces (holds for waits) — what the seed flew.

Each drone gets one degree-1 piece (in a degree-7 slot) per action, consecutive waits merged. Unsmoothed: the
velocity steps at every corner, so its accelerations are unbounded; only its speed is held to the limit, by a
uniform stretch when the schedule is faster than vmax.
"""

from __future__ import annotations

import numpy as np

from compiler.grid import StepGrid
from core import bezier
from core.trajectory import Trajectory


def schedule_speed(grid: StepGrid) -> float:
    """Fastest scheduled speed of any drone in any step (m/s)."""
    dist = np.linalg.norm(grid.p1 - grid.p0, axis=2)
    return float((dist / grid.durations[None, :]).max(initial=0.0))


def linear_trajectories(grid: StepGrid, flight_times: np.ndarray) -> list[Trajectory]:
    """Per drone its actions as straight pieces over `flight_times` (m + 1,), the grid's boundaries in flight time.

    A drone's trajectory ends with its last action (it then holds its goal); a drone that never moves holds its
    start for the whole flight."""
    out = []
    n, m = grid.action.shape
    last_action = grid.action.max(axis=1) if m else np.zeros(n, dtype=np.int64)
    for i in range(n):
        act = grid.action[i]
        done = act >= last_action[i]  # trailing hold at the goal (action == len(plan)) or beyond
        ends = _runs(act, grid.p0[i], grid.p1[i])
        cs, ds = [], []
        for s0, s1 in ends:
            if done[s0] and not _moves(grid, i, s0):
                break
            ctrl = np.zeros((4, bezier.SIZE))
            ctrl[:3] = bezier.elevate_linear(grid.p0[i, s0], grid.p1[i, s1])
            cs.append(ctrl)
            ds.append(flight_times[s1 + 1] - flight_times[s0])
        if not cs:
            ctrl = np.zeros((4, bezier.SIZE))
            ctrl[:3] = grid.p0[i, 0][:, None]
            cs, ds = [ctrl], [flight_times[-1] - flight_times[0]]
        out.append(Trajectory.from_bezier(np.array(cs), np.array(ds)))
    return out


def _moves(grid: StepGrid, i: int, s: int) -> bool:
    return bool(np.any(grid.p0[i, s] != grid.p1[i, s]))


def _runs(action: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [s0, s1] of steps in one action, or of consecutive waits at one point."""
    runs: list[tuple[int, int]] = []
    still = np.all(p0 == p1, axis=1)
    for s in range(len(action)):
        if runs:
            s0, _ = runs[-1]
            same_action = action[s] == action[s0]
            both_still = still[s] and np.all(still[s0 : s]) and np.array_equal(p0[s], p0[s0])
            if same_action or both_still:
                runs[-1] = (s0, s)
                continue
        runs.append((s, s))
    return runs
