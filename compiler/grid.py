"""The global step grid: the union of every drone's action boundaries, so all drones share piece times.

Within one global step every drone is inside one action (a straight constant-velocity move or a wait), so its
scheduled position is linear in time there: the basis for per-step separating planes and the shared time warp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.model import Schedule

#: Boundaries closer than this (s) are one boundary (boOX prints 3 decimals; floating noise is far below).
SNAP = 1e-6


@dataclass(frozen=True, eq=False)
class StepGrid:
    """Steps [times[s], times[s+1]] in schedule time and, per drone i and step s, what it does.

    p0, p1 (n, m, 3): scheduled positions at the step's ends; seg0, seg1 (n, m, 3): the whole action's segment
    (for corridors and tubes); action (n, m): index into the drone's plan (len(plan) = holding at the goal);
    active (n, m): inside the drone's window from its first move to the end of its last move."""

    times: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    seg0: np.ndarray
    seg1: np.ndarray
    action: np.ndarray
    active: np.ndarray

    @property
    def n_steps(self) -> int:
        return len(self.times) - 1

    @property
    def durations(self) -> np.ndarray:
        return np.diff(self.times)


def step_grid(schedule: Schedule) -> StepGrid:
    """Build the global step grid of a schedule (at least one step, even for a schedule of waits)."""
    a = schedule.arrays
    n = schedule.problem.n_agents
    end = max(schedule.makespan, 0.0)
    raw = np.unique(np.concatenate([[0.0, end], a.t0, a.t1]))
    keep = np.concatenate([[True], np.diff(raw) > SNAP])
    times = raw[keep]
    if len(times) == 1:  # nobody moves: one short hold step
        times = np.array([0.0, 1e-3])
    else:
        times[-1] = end
    m = len(times) - 1
    pos = schedule.positions(times) if n else np.zeros((0, m + 1, 3))
    mid = (times[:-1] + times[1:]) / 2
    action = np.zeros((n, m), dtype=np.int64)
    seg0 = np.empty((n, m, 3))
    seg1 = np.empty((n, m, 3))
    active = np.zeros((n, m), dtype=bool)
    starts = schedule.problem.start_positions()
    for i in range(n):
        sl = slice(a.offsets[i], a.offsets[i + 1])
        t0, t1 = a.t0[sl], a.t1[sl]
        k = np.searchsorted(t1, mid, side="left")  # first action ending after the midpoint
        action[i] = k
        inside = k < len(t1)
        kk = np.minimum(k, max(len(t1) - 1, 0))
        if len(t1):
            seg0[i] = np.where(inside[:, None], a.p0[sl][kk], a.p1[sl][-1])
            seg1[i] = np.where(inside[:, None], a.p1[sl][kk], a.p1[sl][-1])
            moving = a.u[sl] != a.v[sl]
            if moving.any():
                first = t0[np.flatnonzero(moving)[0]]
                last = t1[np.flatnonzero(moving)[-1]]
                active[i] = (mid > first) & (mid < last)
        else:
            seg0[i] = starts[i]
            seg1[i] = starts[i]
    return StepGrid(times, pos[:, :-1].copy(), pos[:, 1:].copy(), seg0, seg1, action, active)


def quantise_ms(times: np.ndarray, up: bool = False) -> np.ndarray:
    """Boundaries (m + 1,) rounded (`up`: each step rounded up) to whole ms, each step ≥ 1 ms, starting at 0."""
    t = np.asarray(times, dtype=float)
    if up:
        steps = np.maximum(np.ceil(np.diff(t) * 1000.0 - 1e-6), 1.0)
        return np.concatenate([[0.0], np.cumsum(steps)]) / 1000.0
    ms = np.rint(t * 1000.0)
    steps = np.maximum(np.diff(ms), 1.0)
    return np.concatenate([[0.0], np.cumsum(steps)]) / 1000.0
